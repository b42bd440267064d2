<!-- The Movemaster EX's parallel gripper as the world feels it (lengths in metres).

     The gripper frame is the one server/sim/scene.py draws: origin at P (the centre of
     the stripes' square on the jaws' top edges), x along the gripper axis toward the
     tips, y from the right jaw to the left one, z up at pitch 0. The hand follows the
     mocap body "gripper_target", which the backend puts where the arm's true kinematics
     put P, through a stiff weld: the hand then has real velocities, so that friction
     carries what the jaws hold. Only the two jaws and the palm take part in contacts;
     the forearm and the rest of the arm are drawn by the renderer only. -->
<mujoco model="movemaster_gripper">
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
      <!-- Palm: the gripper body behind the jaws (40 x 48 x 22 mm). -->
      <geom name="palm" class="gripper" type="box" pos="-0.037 0 -0.004"
            size="0.020 0.024 0.011" mass="0.3"/>
      <!-- Each jaw's inner face sits at y = +-q (q: its joint, half the opening). -->
      <body name="jaw_left">
        <joint name="jaw_left" type="slide" axis="0 1 0" range="0 0.017" damping="0.5"/>
        <geom name="jaw_left" class="gripper" type="box" pos="0 0.002 -0.009"
              size="0.017 0.002 0.009" mass="0.02"/>
      </body>
      <body name="jaw_right">
        <joint name="jaw_right" type="slide" axis="0 -1 0" range="0 0.017" damping="0.5"/>
        <geom name="jaw_right" class="gripper" type="box" pos="0 -0.002 -0.009"
              size="0.017 0.002 0.009" mass="0.02"/>
      </body>
    </body>
  </worldbody>
  <equality>
    <weld name="hand" body1="hand" body2="gripper_target" solref="0.004 1"/>
    <!-- One motor drives both jaws through a rack and pinion: they stay symmetric about P,
         so closing jaws centre what they close on (two force-limited servos alone would
         hold an object wherever both happened to meet it). -->
    <joint name="jaws_coupled" joint1="jaw_right" joint2="jaw_left" polycoef="0 1 0 0 0"
           solref="0.004 1"/>
  </equality>
  <actuator>
    <!-- The jaw motor: a position servo per jaw on the half-opening, with a force limit
         (README.md: why 1 N); the coupling above carries only their difference. -->
    <position name="jaw_left" joint="jaw_left" kp="2000" dampratio="1" ctrlrange="0 0.016"
              forcerange="-1 1"/>
    <position name="jaw_right" joint="jaw_right" kp="2000" dampratio="1" ctrlrange="0 0.016"
              forcerange="-1 1"/>
  </actuator>
</mujoco>
