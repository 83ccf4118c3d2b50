<!--
  SMPLHumanoid (thesis section 5.5.1, appendix C.2 / table C.2, actuators per C.3).

  GENERATED FILE: do not edit by hand. Regenerate with
      git --git-dir=<PHC clone>/.git show \
        79ec27653988d3d4b51ff63772aef0753b6ed230:phc/data/assets/mjcf/smpl_humanoid.xml > /tmp/phc.xml
      python3 scripts/gen_smpl_humanoid.py /tmp/phc.xml
  (Python 3 standard library only; writes envs/assets/smpl_humanoid.xml.)

  Provenance: body tree, body offsets, geoms (type, size, pos/fromto, density), joint axes and
  joint armature are the numbers of PHC's phc/data/assets/mjcf/smpl_humanoid.xml (Luo et al.
  2023, github.com/ZhengyiLuo/PHC, license BSD-3-Clause-Clear, Copyright (c) 2023 Carnegie
  Mellon University) at the commit the thesis cites:
    https://github.com/ZhengyiLuo/PHC/blob/79ec27653988d3d4b51ff63772aef0753b6ed230/phc/data/assets/mjcf/smpl_humanoid.xml
  That model is the neutral-shape SMPL body in the T-pose, z up, facing +x, left side at +y.
  (PHC's later commits rewrote the file y-up with other ranges; the generator refuses those.)

  Changes from PHC, as thesis C.2 describes:
  - Joints: 49 of PHC's 69 hinges (23 bodies x 3 axes) are kept, exactly the rows of table C.2.
    NOTE: C.2's prose lists the 20 removed joints as "toe xy-axes, neck x-axis, head y-axis,
    thorax y-axis, elbow xy-axes, wrist y-axis, and hand xyz-axes", which disagrees with table
    C.2: the table keeps Toe y and Head y,z (so toe x,z and head x are the removed ones). This
    file follows the TABLE. Removed (20):
      L_Toe_x L_Toe_z R_Toe_x R_Toe_z Neck_x Head_x L_Thorax_y L_Elbow_x L_Elbow_y L_Wrist_y
      L_Hand_x L_Hand_y L_Hand_z R_Thorax_y R_Elbow_x R_Elbow_y R_Wrist_y R_Hand_x R_Hand_y
      R_Hand_z.
    Prose and table agree on neck x, thorax y, elbow x,y, wrist y and hand x,y,z; they differ on
    the toe (prose removes x,y; table x,z) and the head (prose removes y; table x). The table's
    choice keeps the toe's flexion axis (y) and removes head x, which PHC limits to +-5.625 deg
    like neck x.
  - Stiffness, damping and range of every kept hinge are table C.2's (the prose says PHC's
    stiffness / 40 and damping / 10; the table's damping is exactly that, its stiffness is 20
    everywhere, which is PHC/40 only for hips, knees and ankles: the table is followed). Ranges
    are radians from the table's pi fractions, including Shoulder z = -4 pi .. 4 pi (sic).
    Springs pull toward qpos0, the T-pose, as in PHC.
  - PHC's motors (gear 500) are replaced by filtered position actuators (thesis 5.4, C.3), one
    per kept hinge, in qpos order: kp = 250, forcerange [-250, 250], dynprm 0.03, ctrlrange
    [-1, 1], gainprm = kp*slope, biasprm = [kp*(qmin - slope*umin), -kp, 0],
    slope = (qmax - qmin)/(umax - umin). Note ctrl = 0 targets the middle of each range (e.g.
    knees and elbows bent 90 deg), so zero control does not hold the T-pose.
  - timestep 1/120 s (thesis 5.5.1; PHC 0.00555) with the implicitfast integrator; the root is a
    free joint named "root" on the Pelvis body (PHC: "Pelvis"), placed at x = y = 0 and at the
    height that puts the lowest foot geom on the floor (PHC's pelvis offset is SMPL's, feet
    below the floor). Geoms are named after their bodies. PHC's geom and joint defaults
    (condim 1, friction 1 .05 .05, solimp .9 .99 .003, solref .015 1, solimplimit 0 .99 .01) are
    kept; self-collisions are on as in PHC (MuJoCo excludes parent-child pairs), except
    Chest-Head, which overlap by 3.4 mm in the T-pose.
  - Added: 16 tracking sites tracking[<marker>] at the joint centres (body origins) named
    below, for the shared CMU clips' markers, and this project's floor, light and materials.

  Thesis joint group -> PHC body (SMPL joint): the table's group names are PHC's body names,
  with L_/R_ for the sided rows. Hinge names are PHC's, <body>_<axis>, axes in the body frame
  (x forward, y left, z up in the T-pose; left and right share axes, hence the mirrored elbow
  ranges). Kept hinges per body:
    L_Hip            kept xyz  removed -
    L_Knee           kept xyz  removed -
    L_Ankle          kept xyz  removed -
    L_Toe            kept y    removed xz
    R_Hip            kept xyz  removed -
    R_Knee           kept xyz  removed -
    R_Ankle          kept xyz  removed -
    R_Toe            kept y    removed xz
    Torso            kept xyz  removed -
    Spine            kept xyz  removed -
    Chest            kept xyz  removed -
    Neck             kept yz   removed x
    Head             kept yz   removed x
    L_Thorax         kept xz   removed y
    L_Shoulder       kept xyz  removed -
    L_Elbow          kept z    removed xy
    L_Wrist          kept xz   removed y
    R_Thorax         kept xz   removed y
    R_Shoulder       kept xyz  removed -
    R_Elbow          kept z    removed xy
    R_Wrist          kept xz   removed y
    L_Hand, R_Hand (SMPL hands)      -> none: welded to the wrist.
  PHC's Torso, Spine and Chest are SMPL's spine1, spine2 and spine3; Thorax is SMPL's collar.

  Tracking sites (marker -> body origin): pelvis Pelvis, head Head, l/rtoe L_/R_Toe,
  l/rheel L_/R_Ankle, l/rknee L_/R_Knee, l/rhand L_/R_Wrist, l/relbow L_/R_Elbow,
  l/rshoulder L_/R_Shoulder, l/rhip L_/R_Hip. Why joint centres, and why the clips' "heel" is
  the ankle and "hand" the wrist: the shared clips (shared/motions/cmu) are AMASS sequences whose
  markers are neutral-SMPL joint positions; their marker distances equal this body's offsets to
  1 mm (|lknee-lheel| = 0.401 = |L_Ankle offset|, |lelbow-lhand| = 0.249 = |L_Wrist offset|,
  |lheel-ltoe| = 0.134 = |L_Toe offset|, ...). runs/track/smpl_sites.toml is the site map.

  qpos layout: nq = 7 + 49, nv = 6 + 49: root (xyz, quat wxyz), then the
  hinges in the order of the actuator block at the end of this file.
-->
<mujoco model="SMPLHumanoid">
  <compiler angle="radian" autolimits="true"/>

  <!-- 1/120 s: the largest step the thesis found stable for this body (5.5.1), also the
       planner's step (H = 54 knots for the 0.45 s horizon). implicitfast integrates the joint
       damping implicitly, as for SimpleHumanoid. -->
  <option timestep="0.00833333333333" integrator="implicitfast"/>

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
    <default class="smpl">
      <!-- PHC's geom and joint defaults; per-joint stiffness, damping, range and armature are
           written on each joint (table C.2; armature PHC's). -->
      <geom type="capsule" condim="1" friction="1 .05 .05" solimp=".9 .99 .003" solref=".015 1"
            material="self" contype="1" conaffinity="1"/>
      <joint type="hinge" limited="true" solimplimit="0 .99 .01"/>
      <!-- tracking sites: group 3 keeps them hidden in the viewer by default -->
      <default class="tracking">
        <site type="sphere" size=".02" rgba="1 0 0 1" group="3"/>
      </default>
    </default>

    <!-- Filtered position servos (thesis C.3), as in simple_humanoid.xml: act follows ctrl
         with time constant 0.03 s and force = gain*act + b0 - kp*q = kp*(q_target(act) - q),
         q_target = qmin + slope*(act - umin). Per-joint gainprm/biasprm are on each actuator. -->
    <general dyntype="filter" dynprm="0.03" gaintype="fixed" biastype="affine"
             ctrllimited="true" ctrlrange="-1 1" forcelimited="true"/>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="50 50 .05" material="grid" condim="3" contype="1"
          conaffinity="1"/>
    <light name="sun" pos="0 0 6" dir="0 0 -1" directional="true" diffuse=".6 .6 .6"/>

    <!-- zero pose (T-pose) with the lowest foot geom 1 mm above the floor -->
    <body name="Pelvis" pos="0 0 0.9377" childclass="smpl">
      <light name="top" pos="0 0 2" mode="trackcom"/>
      <camera name="side" pos="0 -3 0.3" xyaxes="1 0 0 0 1 3" mode="trackcom"/>
      <freejoint name="root"/>
      <geom name="Pelvis" type="sphere" size="0.0942" density="4629.62963"/>
      <site name="tracking[pelvis]" class="tracking"/>
      <body name="L_Hip" pos="-0.0068 0.0695 -0.0914">
        <joint name="L_Hip_x" axis="1 0 0" stiffness="20" damping="8" armature="0.02" range="-1.570796327 1.570796327"/>
        <joint name="L_Hip_y" axis="0 1 0" stiffness="20" damping="8" armature="0.02" range="-1.570796327 1.570796327"/>
        <joint name="L_Hip_z" axis="0 0 1" stiffness="20" damping="8" armature="0.02" range="-1.570796327 1.570796327"/>
        <geom name="L_Hip" type="capsule" fromto="-0.0009 0.0069 -0.075 -0.0036 0.0274 -0.3002" size="0.0615" density="2040.816327"/>
        <site name="tracking[lhip]" class="tracking"/>
        <body name="L_Knee" pos="-0.0045 0.0343 -0.3752">
          <joint name="L_Knee_x" axis="1 0 0" stiffness="20" damping="8" armature="0.02" range="-0.09817477042 0.09817477042"/>
          <joint name="L_Knee_y" axis="0 1 0" stiffness="20" damping="8" armature="0.02" range="0 3.141592654"/>
          <joint name="L_Knee_z" axis="0 0 1" stiffness="20" damping="8" armature="0.02" range="-0.09817477042 0.09817477042"/>
          <geom name="L_Knee" type="capsule" fromto="-0.0087 -0.0027 -0.0796 -0.035 -0.0109 -0.3184" size="0.0541" density="1234.567901"/>
          <site name="tracking[lknee]" class="tracking"/>
          <body name="L_Ankle" pos="-0.0437 -0.0136 -0.398">
            <joint name="L_Ankle_x" axis="1 0 0" stiffness="20" damping="8" armature="0.02" range="-0.7853981634 0.7853981634"/>
            <joint name="L_Ankle_y" axis="0 1 0" stiffness="20" damping="8" armature="0.02" range="-1.570796327 1.570796327"/>
            <joint name="L_Ankle_z" axis="0 0 1" stiffness="20" damping="8" armature="0.02" range="-0.7853981634 0.7853981634"/>
            <geom name="L_Ankle" type="box" pos="0.0242 0.0233 -0.0239" size="0.085 0.0483 0.0464" density="1000"/>
            <site name="tracking[lheel]" class="tracking"/>
            <body name="L_Toe" pos="0.1193 0.0264 -0.0558">
              <joint name="L_Toe_y" axis="0 1 0" stiffness="20" damping="5" armature="0.02" range="-3.141592654 3.141592654"/>
              <geom name="L_Toe" type="box" pos="0.0248 -0.003 0.0055" size="0.0496 0.0478 0.02" density="1000"/>
              <site name="tracking[ltoe]" class="tracking"/>
            </body>
          </body>
        </body>
      </body>
      <body name="R_Hip" pos="-0.0043 -0.0677 -0.0905">
        <joint name="R_Hip_x" axis="1 0 0" stiffness="20" damping="8" armature="0.02" range="-1.570796327 1.570796327"/>
        <joint name="R_Hip_y" axis="0 1 0" stiffness="20" damping="8" armature="0.02" range="-1.570796327 1.570796327"/>
        <joint name="R_Hip_z" axis="0 0 1" stiffness="20" damping="8" armature="0.02" range="-1.570796327 1.570796327"/>
        <geom name="R_Hip" type="capsule" fromto="-0.0018 -0.0077 -0.0765 -0.0071 -0.0306 -0.3061" size="0.0606" density="2040.816327"/>
        <site name="tracking[rhip]" class="tracking"/>
        <body name="R_Knee" pos="-0.0089 -0.0383 -0.3826">
          <joint name="R_Knee_x" axis="1 0 0" stiffness="20" damping="8" armature="0.02" range="-0.09817477042 0.09817477042"/>
          <joint name="R_Knee_y" axis="0 1 0" stiffness="20" damping="8" armature="0.02" range="0 3.141592654"/>
          <joint name="R_Knee_z" axis="0 0 1" stiffness="20" damping="8" armature="0.02" range="-0.09817477042 0.09817477042"/>
          <geom name="R_Knee" type="capsule" fromto="-0.0085 0.0032 -0.0797 -0.0338 0.0126 -0.3187" size="0.0541" density="1234.567901"/>
          <site name="tracking[rknee]" class="tracking"/>
          <body name="R_Ankle" pos="-0.0423 0.0158 -0.3984">
            <joint name="R_Ankle_x" axis="1 0 0" stiffness="20" damping="8" armature="0.02" range="-0.7853981634 0.7853981634"/>
            <joint name="R_Ankle_y" axis="0 1 0" stiffness="20" damping="8" armature="0.02" range="-1.570796327 1.570796327"/>
            <joint name="R_Ankle_z" axis="0 0 1" stiffness="20" damping="8" armature="0.02" range="-0.7853981634 0.7853981634"/>
            <geom name="R_Ankle" type="box" pos="0.0256 -0.0212 -0.0174" size="0.0865 0.0483 0.0478" density="1000"/>
            <site name="tracking[rheel]" class="tracking"/>
            <body name="R_Toe" pos="0.1233 -0.0254 -0.0481">
              <joint name="R_Toe_y" axis="0 1 0" stiffness="20" damping="5" armature="0.02" range="-3.141592654 3.141592654"/>
              <geom name="R_Toe" type="box" pos="0.0227 0.0042 0.0045" size="0.0493 0.0479 0.0216" density="1000"/>
              <site name="tracking[rtoe]" class="tracking"/>
            </body>
          </body>
        </body>
      </body>
      <body name="Torso" pos="-0.0267 -0.0025 0.109">
        <joint name="Torso_x" axis="1 0 0" stiffness="20" damping="10" armature="0.02" range="-1.047197551 1.047197551"/>
        <joint name="Torso_y" axis="0 1 0" stiffness="20" damping="10" armature="0.02" range="-1.047197551 1.047197551"/>
        <joint name="Torso_z" axis="0 0 1" stiffness="20" damping="10" armature="0.02" range="-1.047197551 1.047197551"/>
        <geom name="Torso" type="capsule" fromto="0.0005 0.0025 0.0608 0.0006 0.003 0.0743" size="0.0769" density="2040.816327"/>
        <body name="Spine" pos="0.0011 0.0055 0.1352">
          <joint name="Spine_x" axis="1 0 0" stiffness="20" damping="10" armature="0.02" range="-1.047197551 1.047197551"/>
          <joint name="Spine_y" axis="0 1 0" stiffness="20" damping="10" armature="0.02" range="-1.047197551 1.047197551"/>
          <joint name="Spine_z" axis="0 0 1" stiffness="20" damping="10" armature="0.02" range="-1.047197551 1.047197551"/>
          <geom name="Spine" type="capsule" fromto="0.0114 0.0007 0.0238 0.014 0.0008 0.0291" size="0.0755" density="2040.816327"/>
          <body name="Chest" pos="0.0254 0.0015 0.0529">
            <joint name="Chest_x" axis="1 0 0" stiffness="20" damping="10" armature="0.02" range="-1.047197551 1.047197551"/>
            <joint name="Chest_y" axis="0 1 0" stiffness="20" damping="10" armature="0.02" range="-1.047197551 1.047197551"/>
            <joint name="Chest_z" axis="0 0 1" stiffness="20" damping="10" armature="0.02" range="-1.047197551 1.047197551"/>
            <geom name="Chest" type="capsule" fromto="-0.0173 -0.0009 0.0682 -0.0212 -0.001 0.0833" size="0.1002" density="2040.816327"/>
            <body name="Neck" pos="-0.0429 -0.0028 0.2139">
              <joint name="Neck_y" axis="0 1 0" stiffness="20" damping="5" armature="0.02" range="-1.570796327 1.570796327"/>
              <joint name="Neck_z" axis="0 0 1" stiffness="20" damping="5" armature="0.02" range="-1.570796327 1.570796327"/>
              <geom name="Neck" type="capsule" fromto="0.0103 0.001 0.013 0.0411 0.0041 0.052" size="0.0436" density="1000"/>
              <body name="Head" pos="0.0513 0.0052 0.065">
                <joint name="Head_y" axis="0 1 0" stiffness="20" damping="5" armature="0.02" range="-1.570796327 1.570796327"/>
                <joint name="Head_z" axis="0 0 1" stiffness="20" damping="5" armature="0.02" range="-1.570796327 1.570796327"/>
                <geom name="Head" type="sphere" size="0.1011" density="1000"/>
                <site name="tracking[head]" class="tracking"/>
              </body>
            </body>
            <body name="L_Thorax" pos="-0.0341 0.0788 0.1217">
              <joint name="L_Thorax_x" axis="1 0 0" stiffness="20" damping="5" armature="0.02" range="-0.09817477042 0.09817477042"/>
              <joint name="L_Thorax_z" axis="0 0 1" stiffness="20" damping="5" armature="0.02" range="-0.09817477042 0.09817477042"/>
              <geom name="L_Thorax" type="capsule" fromto="-0.0018 0.0182 0.0061 -0.0071 0.0728 0.0244" size="0.0521" density="1000"/>
              <body name="L_Shoulder" pos="-0.0089 0.091 0.0305">
                <joint name="L_Shoulder_x" axis="1 0 0" stiffness="20" damping="5" armature="0.02" range="-3.141592654 3.141592654"/>
                <joint name="L_Shoulder_y" axis="0 1 0" stiffness="20" damping="5" armature="0.02" range="-3.141592654 3.141592654"/>
                <joint name="L_Shoulder_z" axis="0 0 1" stiffness="20" damping="5" armature="0.02" range="-12.56637061 12.56637061"/>
                <geom name="L_Shoulder" type="capsule" fromto="-0.0055 0.0519 -0.0026 -0.022 0.2077 -0.0102" size="0.0517" density="1000"/>
                <site name="tracking[lshoulder]" class="tracking"/>
                <body name="L_Elbow" pos="-0.0275 0.2596 -0.0128">
                  <joint name="L_Elbow_z" axis="0 0 1" stiffness="20" damping="5" armature="0.02" range="-3.141592654 0"/>
                  <geom name="L_Elbow" type="capsule" fromto="-0.0002 0.0498 0.0018 -0.0009 0.1994 0.0072" size="0.0405" density="1000"/>
                  <site name="tracking[lelbow]" class="tracking"/>
                  <body name="L_Wrist" pos="-0.0012 0.2492 0.009">
                    <joint name="L_Wrist_x" axis="1 0 0" stiffness="20" damping="3" armature="0.02" range="-3.141592654 3.141592654"/>
                    <joint name="L_Wrist_z" axis="0 0 1" stiffness="20" damping="3" armature="0.02" range="-3.141592654 3.141592654"/>
                    <geom name="L_Wrist" type="capsule" fromto="-0.003 0.0168 -0.0016 -0.012 0.0672 -0.0065" size="0.0318" density="1000"/>
                    <site name="tracking[lhand]" class="tracking"/>
                    <body name="L_Hand" pos="-0.0149 0.084 -0.0082">
                      <geom name="L_Hand" type="sphere" size="0.0337" density="1000"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
            <body name="R_Thorax" pos="-0.0386 -0.0818 0.1188">
              <joint name="R_Thorax_x" axis="1 0 0" stiffness="20" damping="5" armature="0.02" range="-0.09817477042 0.09817477042"/>
              <joint name="R_Thorax_z" axis="0 0 1" stiffness="20" damping="5" armature="0.02" range="-0.09817477042 0.09817477042"/>
              <geom name="R_Thorax" type="capsule" fromto="-0.0018 -0.0192 0.0065 -0.0073 -0.0768 0.026" size="0.0511" density="1000"/>
              <body name="R_Shoulder" pos="-0.0091 -0.096 0.0326">
                <joint name="R_Shoulder_x" axis="1 0 0" stiffness="20" damping="5" armature="0.02" range="-3.141592654 3.141592654"/>
                <joint name="R_Shoulder_y" axis="0 1 0" stiffness="20" damping="5" armature="0.02" range="-3.141592654 3.141592654"/>
                <joint name="R_Shoulder_z" axis="0 0 1" stiffness="20" damping="5" armature="0.02" range="-12.56637061 12.56637061"/>
                <geom name="R_Shoulder" type="capsule" fromto="-0.0043 -0.0507 -0.0027 -0.0171 -0.203 -0.0107" size="0.0531" density="1000"/>
                <site name="tracking[rshoulder]" class="tracking"/>
                <body name="R_Elbow" pos="-0.0214 -0.2537 -0.0133">
                  <joint name="R_Elbow_z" axis="0 0 1" stiffness="20" damping="5" armature="0.02" range="0 3.141592654"/>
                  <geom name="R_Elbow" type="capsule" fromto="-0.0011 -0.0511 0.0016 -0.0044 -0.2042 0.0062" size="0.0408" density="1000"/>
                  <site name="tracking[relbow]" class="tracking"/>
                  <body name="R_Wrist" pos="-0.0056 -0.2553 0.0078">
                    <joint name="R_Wrist_x" axis="1 0 0" stiffness="20" damping="3" armature="0.02" range="-3.141592654 3.141592654"/>
                    <joint name="R_Wrist_z" axis="0 0 1" stiffness="20" damping="3" armature="0.02" range="-3.141592654 3.141592654"/>
                    <geom name="R_Wrist" type="capsule" fromto="-0.0021 -0.0169 -0.0012 -0.0083 -0.0677 -0.0049" size="0.0326" density="1000"/>
                    <site name="tracking[rhand]" class="tracking"/>
                    <body name="R_Hand" pos="-0.0103 -0.0846 -0.0061">
                      <geom name="R_Hand" type="sphere" size="0.034" density="1000"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- MuJoCo excludes parent-child pairs only. In the T-pose the Head sphere already overlaps
       the Chest capsule (its grandparent) by 3.4 mm, a permanent contact that would push the
       head, so that pair is excluded; no other pair touches in the zero pose. -->
  <contact>
    <exclude body1="Chest" body2="Head"/>
  </contact>

  <!-- One actuator per kept hinge, in qpos order; kp = 250 and forcerange [-250, 250] for every
       row of table C.2. gainprm = kp*slope, biasprm = [kp*(qmin + slope), -kp, 0]. -->
  <actuator>
    <general name="L_Hip_x"      joint="L_Hip_x"      gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Hip_y"      joint="L_Hip_y"      gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Hip_z"      joint="L_Hip_z"      gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Knee_x"     joint="L_Knee_x"     gainprm="24.54369261" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Knee_y"     joint="L_Knee_y"     gainprm="392.6990817" biasprm="392.6990817 -250 0" forcerange="-250 250"/>
    <general name="L_Knee_z"     joint="L_Knee_z"     gainprm="24.54369261" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Ankle_x"    joint="L_Ankle_x"    gainprm="196.3495408" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Ankle_y"    joint="L_Ankle_y"    gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Ankle_z"    joint="L_Ankle_z"    gainprm="196.3495408" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Toe_y"      joint="L_Toe_y"      gainprm="785.3981634" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Hip_x"      joint="R_Hip_x"      gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Hip_y"      joint="R_Hip_y"      gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Hip_z"      joint="R_Hip_z"      gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Knee_x"     joint="R_Knee_x"     gainprm="24.54369261" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Knee_y"     joint="R_Knee_y"     gainprm="392.6990817" biasprm="392.6990817 -250 0" forcerange="-250 250"/>
    <general name="R_Knee_z"     joint="R_Knee_z"     gainprm="24.54369261" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Ankle_x"    joint="R_Ankle_x"    gainprm="196.3495408" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Ankle_y"    joint="R_Ankle_y"    gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Ankle_z"    joint="R_Ankle_z"    gainprm="196.3495408" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Toe_y"      joint="R_Toe_y"      gainprm="785.3981634" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Torso_x"      joint="Torso_x"      gainprm="261.7993878" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Torso_y"      joint="Torso_y"      gainprm="261.7993878" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Torso_z"      joint="Torso_z"      gainprm="261.7993878" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Spine_x"      joint="Spine_x"      gainprm="261.7993878" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Spine_y"      joint="Spine_y"      gainprm="261.7993878" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Spine_z"      joint="Spine_z"      gainprm="261.7993878" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Chest_x"      joint="Chest_x"      gainprm="261.7993878" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Chest_y"      joint="Chest_y"      gainprm="261.7993878" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Chest_z"      joint="Chest_z"      gainprm="261.7993878" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Neck_y"       joint="Neck_y"       gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Neck_z"       joint="Neck_z"       gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Head_y"       joint="Head_y"       gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="Head_z"       joint="Head_z"       gainprm="392.6990817" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Thorax_x"   joint="L_Thorax_x"   gainprm="24.54369261" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Thorax_z"   joint="L_Thorax_z"   gainprm="24.54369261" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Shoulder_x" joint="L_Shoulder_x" gainprm="785.3981634" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Shoulder_y" joint="L_Shoulder_y" gainprm="785.3981634" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Shoulder_z" joint="L_Shoulder_z" gainprm="3141.592654" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Elbow_z"    joint="L_Elbow_z"    gainprm="392.6990817" biasprm="-392.6990817 -250 0" forcerange="-250 250"/>
    <general name="L_Wrist_x"    joint="L_Wrist_x"    gainprm="785.3981634" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="L_Wrist_z"    joint="L_Wrist_z"    gainprm="785.3981634" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Thorax_x"   joint="R_Thorax_x"   gainprm="24.54369261" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Thorax_z"   joint="R_Thorax_z"   gainprm="24.54369261" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Shoulder_x" joint="R_Shoulder_x" gainprm="785.3981634" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Shoulder_y" joint="R_Shoulder_y" gainprm="785.3981634" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Shoulder_z" joint="R_Shoulder_z" gainprm="3141.592654" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Elbow_z"    joint="R_Elbow_z"    gainprm="392.6990817" biasprm="392.6990817 -250 0" forcerange="-250 250"/>
    <general name="R_Wrist_x"    joint="R_Wrist_x"    gainprm="785.3981634" biasprm="0 -250 0" forcerange="-250 250"/>
    <general name="R_Wrist_z"    joint="R_Wrist_z"    gainprm="785.3981634" biasprm="0 -250 0" forcerange="-250 250"/>
  </actuator>
</mujoco>
