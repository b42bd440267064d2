<!-- The rig's table and what stands on it (metres, kilograms, seconds). See README.md for
     where the masses and friction coefficients come from. The code adds, per trial, the
     posts and the objects as bodies of the classes below: that is all a trial varies. -->
<mujoco model="graspd_rig">
  <include file="gripper.xml"/>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <default>
    <!-- The paper's object and the boxes: ABS-like plastic, 1050 kg/m^3. -->
    <default class="object">
      <geom contype="1" conaffinity="3" condim="6" density="1050" friction="0.5 0.005 0.0002"
            solref="0.004 1" solimp="0.95 0.99 0.0005" rgba="0.85 0.85 0.85 1"/>
    </default>
    <!-- Distractors: larger light boxes (cardboard-like, 300 kg/m^3). -->
    <default class="distractor">
      <geom contype="1" conaffinity="3" condim="6" density="300" friction="0.5 0.005 0.0002"
            solref="0.004 1" solimp="0.95 0.99 0.0005" rgba="0.8 0.8 0.8 1"/>
    </default>
    <!-- Posts and the table: fixed, painted wood. -->
    <default class="support">
      <geom contype="1" conaffinity="1" condim="4" friction="0.4 0.005 0.0001"
            solref="0.004 1" solimp="0.95 0.99 0.0005" rgba="0.2 0.2 0.2 1"/>
    </default>
  </default>
  <worldbody>
    <geom name="table" class="support" type="plane" size="1 1 0.01"/>
  </worldbody>
</mujoco>
