<!--
  CubeStack (thesis B.3.1): FetchPickAndPlace modified for stacking four cubes on a pad.

  This model REPLACES FETCH'S 7-DoF ARM by a parallel two-finger gripper whose base is welded
  to a mocap body. Fetch moves its end effector the same way (a mocap weld on the gripper
  link), so the action, a Cartesian displacement of the end effector plus a gripper command,
  means what it means there; only the arm's kinematics (and its reach limits) are gone.

  Units: metres, kilograms, seconds. World z = 0 is the floor; the table top is at z = 0.4.
  - Lip: a 4 cm rim along the table's edges (not on Fetch's table), so a cube that random
    exploration shoves or flings stays on the table and every task stays solvable.
  - Pad: light blue, 6 cm square, at the table's centre (x = y = 0). Visual only.
  - Tube: four transparent walls around the pad, inner half-width 4.5 cm (2 cm of clearance on
    each side of a 5 cm cube, room for a cube dropped 1.8 cm off centre), 16 cm tall (a third
    cube still ends inside it), so a stack cannot topple; its top (z = 0.56) is
    below a held cube's bottom when the gripper is 20 cm above a cube's spawn height.
  - Cubes: 5 cm, spawned 14 cm from the pad's centre on the diagonals, at (±0.1, ±0.1): open
    fingers around a cube there clear the tube by 2.5 cm, and a move between a cube and the
    pad is 10 cm along both x and y, which two saturated 5 cm steps cover (Fetch clips the
    action per axis). Masses
    0.4, 0.3, 0.2, 0.1 kg (cube 0 heaviest: the stacking order is by mass, heaviest first);
    colours red, green, blue, yellow.
  - Gripper: spawned with its grip site 30 cm above the pad. Fingers on slide joints (0 =
    closed, 0.05 = fully open, per finger, as Fetch's), position actuators kp 1000; gravity compensated
    (Fetch's arm holds its own weight). The grip site lies between the fingers, 1 cm above
    their tips; the finger pads are 4 cm wide, so a held cube cannot pivot between them.
-->
<mujoco model="cubestack">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <geom friction="1 0.005 0.0001" condim="4" solref="0.01 1"/>
    <default class="wall">
      <geom type="box" rgba="0.7 0.9 1 0.25"/>
    </default>
    <default class="cube">
      <geom type="box" size="0.025 0.025 0.025"/>
    </default>
    <default class="finger">
      <joint type="slide" range="0 0.05" damping="5" armature="0.01"/>
      <geom type="box" size="0.02 0.005 0.03" mass="0.05" rgba="0.3 0.3 0.3 1" friction="1.5 0.01 0.0001"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 2" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.85 0.85 0.85 1"/>
    <geom name="table" type="box" pos="0 0 0.2" size="0.4 0.4 0.2" rgba="0.6 0.45 0.3 1"/>
    <geom name="pad" type="box" pos="0 0 0.4005" size="0.03 0.03 0.0005" rgba="0.55 0.8 1 1"
          contype="0" conaffinity="0"/>
    <site name="pad" pos="0 0 0.4" size="0.005" rgba="0.55 0.8 1 1"/>

    <geom name="lip_px" type="box" pos="0.395 0 0.42" size="0.005 0.4 0.02" rgba="0.5 0.37 0.25 1"/>
    <geom name="lip_nx" type="box" pos="-0.395 0 0.42" size="0.005 0.4 0.02" rgba="0.5 0.37 0.25 1"/>
    <geom name="lip_py" type="box" pos="0 0.395 0.42" size="0.39 0.005 0.02" rgba="0.5 0.37 0.25 1"/>
    <geom name="lip_ny" type="box" pos="0 -0.395 0.42" size="0.39 0.005 0.02" rgba="0.5 0.37 0.25 1"/>

    <geom name="tube_px" class="wall" pos="0.05 0 0.48" size="0.005 0.055 0.08"/>
    <geom name="tube_nx" class="wall" pos="-0.05 0 0.48" size="0.005 0.055 0.08"/>
    <geom name="tube_py" class="wall" pos="0 0.05 0.48" size="0.045 0.005 0.08"/>
    <geom name="tube_ny" class="wall" pos="0 -0.05 0.48" size="0.045 0.005 0.08"/>

    <body name="cube0" pos="0.1 0.1 0.425">
      <freejoint name="cube0"/>
      <geom name="cube0" class="cube" mass="0.4" rgba="0.85 0.2 0.2 1"/>
    </body>
    <body name="cube1" pos="-0.1 0.1 0.425">
      <freejoint name="cube1"/>
      <geom name="cube1" class="cube" mass="0.3" rgba="0.2 0.7 0.3 1"/>
    </body>
    <body name="cube2" pos="-0.1 -0.1 0.425">
      <freejoint name="cube2"/>
      <geom name="cube2" class="cube" mass="0.2" rgba="0.2 0.4 0.9 1"/>
    </body>
    <body name="cube3" pos="0.1 -0.1 0.425">
      <freejoint name="cube3"/>
      <geom name="cube3" class="cube" mass="0.1" rgba="0.95 0.85 0.2 1"/>
    </body>

    <body name="mocap" mocap="true" pos="0 0 0.7">
      <geom type="box" size="0.004 0.004 0.004" rgba="1 0 0 0.3" contype="0" conaffinity="0"/>
    </body>
    <body name="gripper" pos="0 0 0.7" gravcomp="1">
      <freejoint name="gripper"/>
      <site name="grip" pos="0 0 0" size="0.006" rgba="1 0 0 1"/>
      <geom name="palm" type="box" pos="0 0 0.05" size="0.012 0.06 0.01" mass="0.5" rgba="0.2 0.2 0.2 1"/>
      <body name="finger_l" gravcomp="1">
        <joint name="finger_l" class="finger" axis="0 1 0"/>
        <geom name="finger_l" class="finger" pos="0 0.005 0.02"/>
      </body>
      <body name="finger_r" gravcomp="1">
        <joint name="finger_r" class="finger" axis="0 -1 0"/>
        <geom name="finger_r" class="finger" pos="0 -0.005 0.02"/>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="gripper" body2="finger_l"/>
    <exclude body1="gripper" body2="finger_r"/>
    <exclude body1="finger_l" body2="finger_r"/>
  </contact>

  <equality>
    <weld body1="mocap" body2="gripper" solref="0.01 1"/>
  </equality>

  <actuator>
    <position name="finger_l" joint="finger_l" kp="1000" ctrlrange="0 0.05"/>
    <position name="finger_r" joint="finger_r" kp="1000" ctrlrange="0 0.05"/>
  </actuator>
</mujoco>
