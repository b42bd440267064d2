<!-- The SO-101's gripper as the world feels it (lengths in metres): a fixed jaw and a
     moving jaw on a pivot, as LeRobot's arm has them (docs/so101.md).

     The gripper frame is gripper.xml's: origin at P (the centre of the fiducial plate's
     stripes, on the fixed jaw's top edge and reaching over the gap), x along the gripper
     axis toward the tips, y across (the moving jaw on +y), z up at pitch 0. The fixed
     jaw's inner face is at y = -0.016, so P is over the gap's centre at a 32 mm opening.
     The moving jaw turns about a vertical axis 79.8 mm behind its tip, which at angle 0
     lies against the fixed jaw; at angle q its tip is 79.8 q mm along its arc (what the
     gripper servo's counts measure). Its last 34 mm, the part that meets an object, is
     the box below; the rest of it runs inside the gripper body. The hand follows the mocap
     body "gripper_target" through a stiff weld, as in gripper.xml. -->
<mujoco model="so101_gripper">
  <default>
    <default class="gripper">
      <geom contype="2" conaffinity="1" condim="4" friction="0.6 0.005 0.0001"
            solref="0.004 1" solimp="0.95 0.99 0.0005" rgba="0.06 0.06 0.06 1"/>
    </default>
  </default>
  <worldbody>
    <body name="gripper_target" mocap="true"/>
    <body name="hand" gravcomp="1">
      <freejoint name="hand"/>
      <!-- The gripper body behind the jaws (the wrist-roll servo's housing). -->
      <geom name="palm" class="gripper" type="box" pos="-0.037 0 -0.004"
            size="0.020 0.024 0.011" mass="0.3"/>
      <!-- The fixed jaw: part of the hand, inner face at y = -0.016. -->
      <geom name="jaw_right" class="gripper" type="box" pos="0 -0.018 -0.009"
            size="0.017 0.002 0.009" mass="0.02"/>
      <!-- The moving jaw: pivot 79.8 mm behind the tips (x = 0.017 - 0.0798), on the
           fixed jaw's face line; its box's inner face on the line from pivot to tip. -->
      <body name="jaw_left" pos="-0.0628 -0.016 0">
        <joint name="jaw_left" type="hinge" axis="0 0 1" range="0 0.7" damping="0.002"/>
        <geom name="jaw_left" class="gripper" type="box" pos="0.0628 0.002 -0.009"
              size="0.017 0.002 0.009" mass="0.02"/>
      </body>
    </body>
  </worldbody>
  <equality>
    <weld name="hand" body1="hand" body2="gripper_target" solref="0.004 1"/>
  </equality>
  <actuator>
    <!-- The gripper servo on the jaw's angle, torque-limited as the parallel gripper's
         force (1 N at its tip, 79.8 mm from the pivot); kp: 2000 N/m at the tip. -->
    <position name="jaw_left" joint="jaw_left" kp="12.7" dampratio="1" ctrlrange="0 0.7"
              forcerange="-0.08 0.08"/>
  </actuator>
</mujoco>
