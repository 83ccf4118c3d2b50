<!--
  SimpleHumanoid: written for this project after the proportions of the DeepMind Control
  Suite humanoid (google-deepmind/dm_control, dm_control/suite/humanoid.xml) as modified for
  the MuJoCo MPC humanoid tracking task (google-deepmind/mujoco_mpc,
  mjpc/tasks/humanoid/humanoid.xml.patch and mjpc/tasks/humanoid/tracking/task.xml), with the
  joint stiffness, damping, ranges and actuator parameters of thesis table C.1
  (shared/thesis/table_c1_simplehumanoid.csv) and the actuator map of thesis section C.3.

  Why the geometry follows MJPC's variant rather than plain dm_control: the CMU clips in
  shared/motions/cmu were retargeted to MJPC's model, so their first-frame qpos only reproduces
  the clips' mocap sites when body offsets and joint axes match that model (scripts/check_humanoid.py
  checks this).

  qpos layout (nq = 28, nv = 27): free joint "root" (xyz + quat wxyz), then 21 hinges in the
  dm_control humanoid order, which is the order of the clips' first-frame qpos:
    abdomen_z abdomen_y abdomen_x
    right_hip_x right_hip_z right_hip_y right_knee right_ankle_y right_ankle_x
    left_hip_x  left_hip_z  left_hip_y  left_knee  left_ankle_y  left_ankle_x
    right_shoulder1 right_shoulder2 right_elbow left_shoulder1 left_shoulder2 left_elbow
  Joint names use dm_control's spelling (right_hip_x); MJPC's model calls the same joints
  hip_x_right etc.

  Mirroring: every left-side hinge axis is the true mirror image of the right one through the
  sagittal (x-z) plane. A rotation axis is a pseudo-vector, so its mirror is (x, y, z) -> (-x, y, -z):
  hip_x (1 0 0) -> (-1 0 0), hip_z (0 0 1) -> (0 0 -1), ankle_x (1 0 .5) -> (-1 0 -.5),
  shoulder1 (2 1 1) -> (-2 1 -1), shoulder2 and elbow (0 -1 1) -> (0 -1 -1); y-axis hinges
  (hip_y, knee, ankle_y) are unchanged. With true mirroring the same angle bends both sides the
  same anatomical way, so table C.1's single range per left/right pair applies unchanged to both
  sides and no range is mirrored. This is also MJPC's convention. Plain dm_control differs on
  the left ankle_x and left shoulders (axes not negated, ranges mirrored instead, e.g. shoulders
  -60..85); with those axes the clips' first-frame qpos puts the left hand/elbow ~0.5-0.7 m off.

  Two model choices, decided by measurement (track --eval shared/motions/cmu --seconds 0, all 7
  clips, iLQG defaults, 2026-12-16):
  - Activation dynamics `filter` (Euler, per-step gain dt/theta = 0.556), not `filterexact`
    (0.426): mean MPJPE-g over the 7 clips 0.0395 m against 0.0396 m, all 7 succeeding under
    T^max_0.5 with either; filter keeps MuJoCo's usual first-order servo of thesis C.3.
  - No hamstring tendons: MJPC's humanoid couples hip_y and knee by fixed tendons
    (0.5*hip_y - 0.5*knee within [-0.3, 2]); with them the 7-clip mean MPJPE-g rose to 0.0408 m
    (walk 0.0374 against 0.0325 m), all 7 still succeeding. Table C.1 lists none.
-->
<mujoco model="SimpleHumanoid">
  <compiler angle="radian" autolimits="true"/>

  <!-- 1/60 s is the project's step; MJPC and dm_control run this body at 0.005 s with the
       default Euler integrator. At 1/60 s the joint damping (up to 20 N m s/rad on links whose
       inertia is little more than the 0.01 armature) must be integrated implicitly: RK4, which
       treats it explicitly, blows up within 3 steps. MuJoCo's Euler already handles joint damping
       implicitly, and these servos have no velocity term, so Euler and implicitfast give the same
       trajectories here (checked); implicitfast is chosen because it stays implicit if velocity-
       dependent actuator terms are ever added. -->
  <option timestep="0.0166666666667" integrator="implicitfast"/>

  <statistic extent="2" center="0 0 1"/>

  <visual>
    <headlight ambient=".4 .4 .4" diffuse=".8 .8 .8" specular=".1 .1 .1"/>
    <map znear=".01"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".1 .2 .3" rgb2=".2 .3 .4"
             width="300" height="300" mark="edge" markrgb=".2 .3 .4"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance=".2"/>
    <material name="self" rgba=".7 .5 .3 1"/>
  </asset>

  <default>
    <default class="body">
      <!-- dm_control contact parameters. condim 1 makes self-contacts frictionless; floor
           contacts still get friction because MuJoCo uses the larger condim of the pair and
           the floor keeps the default condim 3. Density is MuJoCo's default 1000 kg/m^3, as
           in the source, which gives the source's total mass (~40.8 kg). -->
      <geom type="capsule" condim="1" friction=".7" solimp=".9 .99 .003" solref=".015 1"
            material="self" contype="1" conaffinity="1"/>
      <!-- armature and the soft joint-limit impedance are dm_control's; stiffness, damping and
           range come from table C.1 via the classes below (radians). -->
      <joint type="hinge" armature=".01" limited="true" solimplimit="0 .99 .01"/>

      <default class="abdomen_z"><joint stiffness="20" damping="20" range="-0.7853981634 0.7853981634"/></default>
      <default class="abdomen_y"><joint stiffness="10" damping="15" range="-1.308996939 0.5235987756"/></default>
      <default class="abdomen_x"><joint stiffness="10" damping="20" range="-0.6108652382 0.6108652382"/></default>
      <default class="hip_x"><joint stiffness="10" damping="10" range="-0.5235987756 0.1745329252"/></default>
      <default class="hip_z"><joint stiffness="10" damping="10" range="-1.047197551 0.6108652382"/></default>
      <default class="hip_y"><joint stiffness="10" damping="15" range="-2.617993878 0.3490658504"/></default>
      <!-- knee axis points -y so that flexion is negative, as in the source -->
      <default class="knee"><joint pos="0 0 .02" axis="0 -1 0" stiffness="1" damping="8" range="-2.792526803 0.03490658504"/></default>
      <default class="ankle_y"><joint pos="0 0 .08" axis="0 1 0" stiffness="6" damping="6" range="-0.872664626 0.872664626"/></default>
      <default class="ankle_x"><joint pos="0 0 .04" stiffness="3" damping="3" range="-0.872664626 0.872664626"/></default>
      <!-- table C.1 widens the shoulders to -120..60 deg (MJPC: -85..60) -->
      <default class="shoulder"><joint stiffness="1" damping="6" range="-2.094395102 1.047197551"/></default>
      <default class="elbow"><joint stiffness="0" damping="5" range="-1.745329252 0.872664626"/></default>

      <!-- tracking sites: group 3 keeps them hidden in the viewer by default -->
      <default class="tracking">
        <site type="sphere" size=".02" rgba="1 0 0 1" group="3"/>
      </default>
    </default>

    <!-- Filtered position servos (thesis C.3): act follows ctrl with time constant 0.03 s, and
         force = gain*act + b0 - kp*q = kp*(q_target(act) - q) with
         q_target = qmin + slope*(act - umin), slope = (qmax - qmin)/(umax - umin), [umin, umax] = [-1, 1],
         so ctrl -1..1 spans the joint range. Per-joint gainprm = kp*slope and
         biasprm = [kp*(qmin - slope*umin), -kp, 0] are written out on each actuator below. -->
    <general dyntype="filter" dynprm="0.03" gaintype="fixed" biastype="affine"
             ctrllimited="true" ctrlrange="-1 1" forcelimited="true"/>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="50 50 .05" material="grid" contype="1" conaffinity="1"/>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true" diffuse=".6 .6 .6"/>

    <!-- start height is MJPC's, which puts the feet on the floor in the zero pose -->
    <body name="torso" pos="0 0 1.282" childclass="body">
      <light name="top" pos="0 0 2" mode="trackcom"/>
      <camera name="side" pos="0 -3 1" xyaxes="1 0 0 0 1 2" mode="trackcom"/>
      <freejoint name="root"/>
      <geom name="torso" fromto="0 -.07 0 0 .07 0" size=".07"/>
      <geom name="upper_waist" fromto="-.01 -.06 -.12 -.01 .06 -.12" size=".06"/>

      <body name="head" pos="0 0 .19">
        <geom name="head" type="sphere" size=".09"/>
        <!-- front surface of the head sphere, as MJPC -->
        <site name="tracking[head]" class="tracking" pos=".09 0 0"/>
      </body>

      <body name="lower_waist" pos="-.01 0 -.26">
        <geom name="lower_waist" fromto="0 -.06 0 0 .06 0" size=".06"/>
        <joint name="abdomen_z" class="abdomen_z" pos="0 0 .065" axis="0 0 1"/>
        <joint name="abdomen_y" class="abdomen_y" pos="0 0 .065" axis="0 1 0"/>

        <body name="pelvis" pos="0 0 -.165">
          <joint name="abdomen_x" class="abdomen_x" pos="0 0 .1" axis="1 0 0"/>
          <geom name="butt" fromto="-.02 -.07 0 -.02 .07 0" size=".09"/>
          <!-- MJPC's pelvis marker sits 7.5 cm above the butt capsule axis -->
          <site name="tracking[pelvis]" class="tracking" pos="0 0 .075"/>

          <body name="right_thigh" pos="0 -.1 -.04">
            <!-- hip markers are offset slightly inward/up from the joint centre, as MJPC -->
            <site name="tracking[rhip]" class="tracking" pos="0 .025 .025"/>
            <joint name="right_hip_x" class="hip_x" axis="1 0 0"/>
            <joint name="right_hip_z" class="hip_z" axis="0 0 1"/>
            <joint name="right_hip_y" class="hip_y" axis="0 1 0"/>
            <geom name="right_thigh" fromto="0 0 0 0 .01 -.34" size=".06"/>
            <body name="right_shin" pos="0 .01 -.4">
              <joint name="right_knee" class="knee"/>
              <site name="tracking[rknee]" class="tracking" pos="0 0 .05"/>
              <geom name="right_shin" fromto="0 0 0 0 0 -.3" size=".049"/>
              <body name="right_foot" pos="0 0 -.39">
                <joint name="right_ankle_y" class="ankle_y"/>
                <joint name="right_ankle_x" class="ankle_x" axis="1 0 .5"/>
                <!-- MJPC's symmetric pair of foot capsules (dm_control's are offset sideways) -->
                <geom name="right_foot1" fromto="-.07 -.01 0 .14 -.03 0" size=".027"/>
                <geom name="right_foot2" fromto="-.07 .01 0 .14 .03 0" size=".027"/>
                <!-- MJPC's heel/toe markers: toe is the ball of the foot, not the capsule tip -->
                <site name="tracking[rheel]" class="tracking" pos="-.05 0 .04"/>
                <site name="tracking[rtoe]" class="tracking" pos=".07 0 -.01"/>
              </body>
            </body>
          </body>

          <body name="left_thigh" pos="0 .1 -.04">
            <site name="tracking[lhip]" class="tracking" pos="0 -.025 .025"/>
            <!-- mirrored axes (see header): same table range as the right side -->
            <joint name="left_hip_x" class="hip_x" axis="-1 0 0"/>
            <joint name="left_hip_z" class="hip_z" axis="0 0 -1"/>
            <joint name="left_hip_y" class="hip_y" axis="0 1 0"/>
            <geom name="left_thigh" fromto="0 0 0 0 -.01 -.34" size=".06"/>
            <body name="left_shin" pos="0 -.01 -.4">
              <joint name="left_knee" class="knee"/>
              <site name="tracking[lknee]" class="tracking" pos="0 0 .05"/>
              <geom name="left_shin" fromto="0 0 0 0 0 -.3" size=".049"/>
              <body name="left_foot" pos="0 0 -.39">
                <joint name="left_ankle_y" class="ankle_y"/>
                <!-- negated w.r.t. dm_control's left ankle_x; required by the clips' qpos -->
                <joint name="left_ankle_x" class="ankle_x" axis="-1 0 -.5"/>
                <geom name="left_foot1" fromto="-.07 -.01 0 .14 -.03 0" size=".027"/>
                <geom name="left_foot2" fromto="-.07 .01 0 .14 .03 0" size=".027"/>
                <site name="tracking[lheel]" class="tracking" pos="-.05 0 .04"/>
                <site name="tracking[ltoe]" class="tracking" pos=".07 0 -.01"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <body name="right_upper_arm" pos="0 -.17 .06">
        <site name="tracking[rshoulder]" class="tracking"/>
        <joint name="right_shoulder1" class="shoulder" axis="2 1 1"/>
        <joint name="right_shoulder2" class="shoulder" axis="0 -1 1"/>
        <geom name="right_upper_arm" fromto="0 0 0 .16 -.16 -.16" size=".04"/>
        <body name="right_lower_arm" pos=".18 -.18 -.18">
          <joint name="right_elbow" class="elbow" axis="0 -1 1"/>
          <site name="tracking[relbow]" class="tracking"/>
          <!-- MJPC puts the hand marker at the wrist end of the forearm -->
          <site name="tracking[rhand]" class="tracking" pos=".13 .13 .13"/>
          <geom name="right_lower_arm" fromto=".01 .01 .01 .17 .17 .17" size=".031"/>
          <body name="right_hand" pos=".18 .18 .18">
            <geom name="right_hand" type="sphere" size=".04"/>
          </body>
        </body>
      </body>

      <body name="left_upper_arm" pos="0 .17 .06">
        <site name="tracking[lshoulder]" class="tracking"/>
        <!-- negated w.r.t. dm_control's left shoulders (which mirror the range instead) -->
        <joint name="left_shoulder1" class="shoulder" axis="-2 1 -1"/>
        <joint name="left_shoulder2" class="shoulder" axis="0 -1 -1"/>
        <geom name="left_upper_arm" fromto="0 0 0 .16 .16 -.16" size=".04"/>
        <body name="left_lower_arm" pos=".18 .18 -.18">
          <joint name="left_elbow" class="elbow" axis="0 -1 -1"/>
          <site name="tracking[lelbow]" class="tracking"/>
          <site name="tracking[lhand]" class="tracking" pos=".13 -.13 .13"/>
          <geom name="left_lower_arm" fromto=".01 -.01 .01 .17 -.17 .17" size=".031"/>
          <body name="left_hand" pos=".18 -.18 .18">
            <geom name="left_hand" type="sphere" size=".04"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- Parent-child pairs are excluded by MuJoCo already; the lower waist sits close enough to
       the thighs to touch them in ordinary poses, so (as MJPC does) those pairs are excluded too. -->
  <contact>
    <exclude body1="lower_waist" body2="right_thigh"/>
    <exclude body1="lower_waist" body2="left_thigh"/>
  </contact>

  <!-- One actuator per hinge, in qpos order (dm_control/MJPC list their motors in a different
       order). gainprm = kp*slope, biasprm = [kp*(qmin + slope), -kp, 0], forcerange = [fmin, fmax]
       from table C.1; numbers computed from the table's exact pi fractions. -->
  <actuator>
    <general name="abdomen_z"       joint="abdomen_z"       gainprm="141.3716694" biasprm="0 -180 0"            forcerange="-180 180"/>
    <general name="abdomen_y"       joint="abdomen_y"       gainprm="274.8893572" biasprm="-117.8097245 -300 0" forcerange="-300 300"/>
    <general name="abdomen_x"       joint="abdomen_x"       gainprm="122.1730476" biasprm="0 -200 0"            forcerange="-200 200"/>
    <general name="right_hip_x"     joint="right_hip_x"     gainprm="69.81317008" biasprm="-34.90658504 -200 0" forcerange="-200 200"/>
    <general name="right_hip_z"     joint="right_hip_z"     gainprm="165.8062789" biasprm="-43.6332313 -200 0"  forcerange="-200 200"/>
    <general name="right_hip_y"     joint="right_hip_y"     gainprm="445.0589593" biasprm="-340.3392041 -300 0" forcerange="-300 300"/>
    <general name="right_knee"      joint="right_knee"      gainprm="226.1946711" biasprm="-220.6096175 -160 0" forcerange="-160 160"/>
    <general name="right_ankle_y"   joint="right_ankle_y"   gainprm="104.7197551" biasprm="0 -120 0"            forcerange="-120 120"/>
    <general name="right_ankle_x"   joint="right_ankle_x"   gainprm="43.6332313"  biasprm="0 -50 0"             forcerange="-50 50"/>
    <general name="left_hip_x"      joint="left_hip_x"      gainprm="69.81317008" biasprm="-34.90658504 -200 0" forcerange="-200 200"/>
    <general name="left_hip_z"      joint="left_hip_z"      gainprm="165.8062789" biasprm="-43.6332313 -200 0"  forcerange="-200 200"/>
    <general name="left_hip_y"      joint="left_hip_y"      gainprm="445.0589593" biasprm="-340.3392041 -300 0" forcerange="-300 300"/>
    <general name="left_knee"       joint="left_knee"       gainprm="226.1946711" biasprm="-220.6096175 -160 0" forcerange="-160 160"/>
    <general name="left_ankle_y"    joint="left_ankle_y"    gainprm="104.7197551" biasprm="0 -120 0"            forcerange="-120 120"/>
    <general name="left_ankle_x"    joint="left_ankle_x"    gainprm="43.6332313"  biasprm="0 -50 0"             forcerange="-50 50"/>
    <general name="right_shoulder1" joint="right_shoulder1" gainprm="188.4955592" biasprm="-62.83185307 -120 0" forcerange="-120 120"/>
    <general name="right_shoulder2" joint="right_shoulder2" gainprm="188.4955592" biasprm="-62.83185307 -120 0" forcerange="-120 120"/>
    <general name="right_elbow"     joint="right_elbow"     gainprm="117.8097245" biasprm="-39.26990817 -90 0"  forcerange="-90 90"/>
    <general name="left_shoulder1"  joint="left_shoulder1"  gainprm="188.4955592" biasprm="-62.83185307 -120 0" forcerange="-120 120"/>
    <general name="left_shoulder2"  joint="left_shoulder2"  gainprm="188.4955592" biasprm="-62.83185307 -120 0" forcerange="-120 120"/>
    <general name="left_elbow"      joint="left_elbow"      gainprm="117.8097245" biasprm="-39.26990817 -90 0"  forcerange="-90 90"/>
  </actuator>
</mujoco>
