#!/usr/bin/env python3
"""Generate envs/assets/smpl_humanoid.xml, the SMPLHumanoid of thesis section 5.5.1 / appendix C.2.

Usage (Python 3 standard library only):

    git --git-dir=<PHC clone>/.git show \\
        79ec27653988d3d4b51ff63772aef0753b6ed230:phc/data/assets/mjcf/smpl_humanoid.xml > /tmp/phc.xml
    python3 scripts/gen_smpl_humanoid.py /tmp/phc.xml [-o envs/assets/smpl_humanoid.xml]

The input is PHC's MuJoCo model (github.com/ZhengyiLuo/PHC, BSD-3-Clause-Clear) at the commit the
thesis cites (footnote of C.2). Later PHC commits rewrote the file y-up with other ranges; the
script refuses such a file. Only numbers are taken from it: the body tree and offsets, the geoms
(type, size, pos/fromto, density), the joint axes and the armature. Everything else -- which
hinges exist, their stiffness, damping and range, the actuators, timestep and tracking sites --
comes from thesis table C.2 / section C.3 as written out below, not from PHC.
"""
import argparse
import math
import os
import sys
import textwrap
import xml.etree.ElementTree as ET

PI = math.pi
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PHC_URL = ("https://github.com/ZhengyiLuo/PHC/blob/79ec27653988d3d4b51ff63772aef0753b6ed230/"
           "phc/data/assets/mjcf/smpl_humanoid.xml")

# Thesis table C.2: (group, axes) -> stiffness, damping, qmin, qmax (rad). kp = 250 and
# [fmin, fmax] = [-250, 250] for every row. A group names PHC bodies: "L_/R_" + group for the
# sided rows, the group itself otherwise. Elbow has one row per side (different ranges).
KP, FMIN, FMAX = 250.0, -250.0, 250.0
TABLE = [
    # group,      sides,      axes,  stiff, damp, qmin,      qmax
    ("Ankle",    ("L", "R"), "xz",  20, 8,  -PI / 4,   PI / 4),
    ("Ankle",    ("L", "R"), "y",   20, 8,  -PI / 2,   PI / 2),
    ("Chest",    (None,),    "xyz", 20, 10, -PI / 3,   PI / 3),
    ("Elbow",    ("L",),     "z",   20, 5,  -PI,       0.0),
    ("Elbow",    ("R",),     "z",   20, 5,  0.0,       PI),
    ("Head",     (None,),    "yz",  20, 5,  -PI / 2,   PI / 2),
    ("Hip",      ("L", "R"), "xyz", 20, 8,  -PI / 2,   PI / 2),
    ("Knee",     ("L", "R"), "xz",  20, 8,  -PI / 32,  PI / 32),
    ("Knee",     ("L", "R"), "y",   20, 8,  0.0,       PI),
    ("Neck",     (None,),    "yz",  20, 5,  -PI / 2,   PI / 2),
    ("Shoulder", ("L", "R"), "xy",  20, 5,  -PI,       PI),
    ("Shoulder", ("L", "R"), "z",   20, 5,  -4 * PI,   4 * PI),  # sic: the table's +-4 pi
    ("Spine",    (None,),    "xyz", 20, 10, -PI / 3,   PI / 3),
    ("Thorax",   ("L", "R"), "xz",  20, 5,  -PI / 32,  PI / 32),
    ("Toe",      ("L", "R"), "y",   20, 5,  -PI,       PI),
    ("Torso",    (None,),    "xyz", 20, 10, -PI / 3,   PI / 3),
    ("Wrist",    ("L", "R"), "xz",  20, 3,  -PI,       PI),
]

# Tracking sites: clip marker -> PHC body; the site sits at the body origin, i.e. at the SMPL
# joint centre. The shared CMU clips are AMASS sequences whose 16 markers are neutral-SMPL joint
# positions: over every clip, |lhip-lknee| = 0.377, |lknee-lheel| = 0.401, |lheel-ltoe| = 0.134,
# |lshoulder-lelbow| = 0.261, |lelbow-lhand| = 0.249, |pelvis-lhip| = 0.115 m (std < 1 mm), which
# are exactly PHC's L_Knee, L_Ankle, L_Toe, L_Elbow, L_Wrist and L_Hip offsets. So the clips'
# "heel" is the ankle joint and their "hand" is the wrist joint.
SITES = [
    ("pelvis", "Pelvis"), ("head", "Head"),
    ("ltoe", "L_Toe"), ("rtoe", "R_Toe"),
    ("lheel", "L_Ankle"), ("rheel", "R_Ankle"),
    ("lknee", "L_Knee"), ("rknee", "R_Knee"),
    ("lhand", "L_Wrist"), ("rhand", "R_Wrist"),
    ("lelbow", "L_Elbow"), ("relbow", "R_Elbow"),
    ("lshoulder", "L_Shoulder"), ("rshoulder", "R_Shoulder"),
    ("lhip", "L_Hip"), ("rhip", "R_Hip"),
]

N_PHC_HINGES, N_KEPT = 69, 49


def fmt(x):
    """A number as MJCF text: 10 significant digits, no '-0'."""
    s = f"{x:.10g}"
    return "0" if s in ("-0", "0") else s


def vec(text):
    return [float(v) for v in text.split()]


def vtext(v):
    return " ".join(fmt(x) for x in v)


def kept_joints():
    """PHC joint name -> (stiffness, damping, qmin, qmax) for every hinge table C.2 lists."""
    out = {}
    for group, sides, axes, k, d, lo, hi in TABLE:
        for side in sides:
            body = group if side is None else f"{side}_{group}"
            for a in axes:
                name = f"{body}_{a}"
                if name in out:
                    sys.exit(f"table C.2 lists {name} twice")
                out[name] = (k, d, lo, hi)
    if len(out) != N_KEPT:
        sys.exit(f"table C.2 rows give {len(out)} hinges, expected {N_KEPT}")
    return out


def check_source(root):
    """Refuses a file that is not the z-up model of the cited commit."""
    bodies = {b.get("name"): b for b in root.iter("body")}
    for need in ["Pelvis"] + [b for _, b in SITES] + ["L_Hand", "R_Hand", "Torso", "Spine",
                                                      "Chest", "Neck", "L_Thorax", "R_Thorax"]:
        if need not in bodies:
            sys.exit(f"input has no body {need}: not PHC's smpl_humanoid.xml")
    knee = vec(bodies["L_Knee"].get("pos"))
    if not knee[2] < -0.3:
        sys.exit("input L_Knee offset is not along -z: this is not the z-up model of PHC commit "
                 "79ec276 (later commits are y-up); see the usage in this script's docstring")
    hinges = [j for j in root.find("worldbody").iter("joint") if j.get("type", "hinge") == "hinge"]
    if len(hinges) != N_PHC_HINGES:
        sys.exit(f"input has {len(hinges)} hinges, expected {N_PHC_HINGES}")
    return bodies


def lowest_point(root_body):
    """Lowest z of any geom in the zero pose, with the root body at the origin (every body and
    geom of the source has the identity orientation)."""
    low = math.inf

    def walk(body, origin):
        nonlocal low
        for g in body.findall("geom"):
            t, size = g.get("type", "capsule"), vec(g.get("size"))
            if g.get("fromto"):
                ft = vec(g.get("fromto"))
                low = min(low, origin[2] + min(ft[2], ft[5]) - size[0])
            else:
                p = vec(g.get("pos", "0 0 0"))
                half = size[2] if t == "box" else size[0]
                if t not in ("box", "sphere"):
                    sys.exit(f"geom type {t} without fromto is not handled")
                low = min(low, origin[2] + p[2] - half)
        for child in body.findall("body"):
            p = vec(child.get("pos"))
            walk(child, [origin[i] + p[i] for i in range(3)])

    walk(root_body, [0.0, 0.0, 0.0])
    return low


def header(kept, removed, mapping_lines):
    removed_txt = textwrap.fill(" ".join(removed), 96, initial_indent="      ",
                                subsequent_indent="      ")
    return f"""
  SMPLHumanoid (thesis section 5.5.1, appendix C.2 / table C.2, actuators per C.3).

  GENERATED FILE: do not edit by hand. Regenerate with
      git --git-dir=<PHC clone>/.git show \\
        79ec27653988d3d4b51ff63772aef0753b6ed230:phc/data/assets/mjcf/smpl_humanoid.xml > /tmp/phc.xml
      python3 scripts/gen_smpl_humanoid.py /tmp/phc.xml
  (Python 3 standard library only; writes envs/assets/smpl_humanoid.xml.)

  Provenance: body tree, body offsets, geoms (type, size, pos/fromto, density), joint axes and
  joint armature are the numbers of PHC's phc/data/assets/mjcf/smpl_humanoid.xml (Luo et al.
  2023, github.com/ZhengyiLuo/PHC, license BSD-3-Clause-Clear, Copyright (c) 2023 Carnegie
  Mellon University) at the commit the thesis cites:
    {PHC_URL}
  That model is the neutral-shape SMPL body in the T-pose, z up, facing +x, left side at +y.
  (PHC's later commits rewrote the file y-up with other ranges; the generator refuses those.)

  Changes from PHC, as thesis C.2 describes:
  - Joints: 49 of PHC's 69 hinges (23 bodies x 3 axes) are kept, exactly the rows of table C.2.
    NOTE: C.2's prose lists the 20 removed joints as "toe xy-axes, neck x-axis, head y-axis,
    thorax y-axis, elbow xy-axes, wrist y-axis, and hand xyz-axes", which disagrees with table
    C.2: the table keeps Toe y and Head y,z (so toe x,z and head x are the removed ones). This
    file follows the TABLE. Removed (20):
{removed_txt}.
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
{mapping_lines}
    L_Hand, R_Hand (SMPL hands)      -> none: welded to the wrist.
  PHC's Torso, Spine and Chest are SMPL's spine1, spine2 and spine3; Thorax is SMPL's collar.

  Tracking sites (marker -> body origin): pelvis Pelvis, head Head, l/rtoe L_/R_Toe,
  l/rheel L_/R_Ankle, l/rknee L_/R_Knee, l/rhand L_/R_Wrist, l/relbow L_/R_Elbow,
  l/rshoulder L_/R_Shoulder, l/rhip L_/R_Hip. Why joint centres, and why the clips' "heel" is
  the ankle and "hand" the wrist: the shared clips (shared/motions/cmu) are AMASS sequences whose
  markers are neutral-SMPL joint positions; their marker distances equal this body's offsets to
  1 mm (|lknee-lheel| = 0.401 = |L_Ankle offset|, |lelbow-lhand| = 0.249 = |L_Wrist offset|,
  |lheel-ltoe| = 0.134 = |L_Toe offset|, ...). runs/track/smpl_sites.toml is the site map.

  qpos layout: nq = 7 + {len(kept)}, nv = 6 + {len(kept)}: root (xyz, quat wxyz), then the
  hinges in the order of the actuator block at the end of this file.
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("phc_xml", help="PHC's smpl_humanoid.xml at commit 79ec276")
    ap.add_argument("-o", "--out", default=os.path.join(ROOT, "envs/assets/smpl_humanoid.xml"))
    args = ap.parse_args()

    src = ET.parse(args.phc_xml).getroot()
    bodies = check_source(src)
    table = kept_joints()
    phc_hinges = [j.get("name") for j in src.find("worldbody").iter("joint") if j.get("type", "hinge") == "hinge"]
    missing = [n for n in table if n not in phc_hinges]
    if missing:
        sys.exit(f"table C.2 joints not in the input: {missing}")
    removed = [n for n in phc_hinges if n not in table]
    if len(removed) != N_PHC_HINGES - N_KEPT:
        sys.exit(f"{len(removed)} hinges removed, expected {N_PHC_HINGES - N_KEPT}")
    site_of = {}
    for marker, body in SITES:
        site_of.setdefault(body, []).append(marker)

    pelvis = bodies["Pelvis"]
    # 1 mm of clearance so the zero pose starts just above the floor, not in it
    height = -lowest_point(pelvis) + 0.001

    lines = []
    order = []  # kept hinges in document (= qpos) order
    per_body = []

    def emit_body(b, depth, is_root):
        ind = "  " * depth
        name = b.get("name")
        pos = [0.0, 0.0, height] if is_root else vec(b.get("pos"))
        cls = ' childclass="smpl"' if is_root else ""
        lines.append(f'{ind}<body name="{name}" pos="{vtext(pos)}"{cls}>')
        if is_root:
            lines.append(f'{ind}  <light name="top" pos="0 0 2" mode="trackcom"/>')
            lines.append(f'{ind}  <camera name="side" pos="0 -3 0.3" xyaxes="1 0 0 0 1 3" '
                         f'mode="trackcom"/>')
            lines.append(f'{ind}  <freejoint name="root"/>')
        kept_here = []
        for j in b.findall("joint"):
            jn = j.get("name")
            if j.get("type", "hinge") != "hinge" or jn not in table:
                continue
            k, d, lo, hi = table[jn]
            attrs = [f'name="{jn}"', f'axis="{vtext(vec(j.get("axis")))}"']
            if vec(j.get("pos", "0 0 0")) != [0.0, 0.0, 0.0]:
                attrs.append(f'pos="{vtext(vec(j.get("pos")))}"')
            attrs += [f'stiffness="{fmt(k)}"', f'damping="{fmt(d)}"',
                      f'armature="{fmt(float(j.get("armature")))}"',
                      f'range="{fmt(lo)} {fmt(hi)}"']
            lines.append(f'{ind}  <joint {" ".join(attrs)}/>')
            order.append(jn)
            kept_here.append(jn[len(name) + 1:])
        per_body.append((name, "".join(kept_here)))
        for gi, g in enumerate(b.findall("geom")):
            t = g.get("type", "capsule")
            attrs = [f'name="{name}"' if gi == 0 else f'name="{name}{gi}"', f'type="{t}"']
            if g.get("fromto"):
                attrs.append(f'fromto="{vtext(vec(g.get("fromto")))}"')
            elif vec(g.get("pos", "0 0 0")) != [0.0, 0.0, 0.0]:
                attrs.append(f'pos="{vtext(vec(g.get("pos")))}"')
            q = g.get("quat")
            if q and vec(q) != [1.0, 0.0, 0.0, 0.0]:
                attrs.append(f'quat="{vtext(vec(q))}"')
            attrs.append(f'size="{vtext(vec(g.get("size")))}"')
            attrs.append(f'density="{fmt(float(g.get("density", "1000")))}"')
            lines.append(f'{ind}  <geom {" ".join(attrs)}/>')
        for marker in site_of.get(name, []):
            lines.append(f'{ind}  <site name="tracking[{marker}]" class="tracking"/>')
        for c in b.findall("body"):
            emit_body(c, depth + 1, False)
        lines.append(f"{ind}</body>")

    emit_body(pelvis, 2, True)
    if len(order) != N_KEPT:
        sys.exit(f"{len(order)} hinges written, expected {N_KEPT}")

    acts = []
    w = max(len(n) for n in order)
    for jn in order:
        _, _, lo, hi = table[jn]
        umin, umax = -1.0, 1.0
        slope = (hi - lo) / (umax - umin)
        gain = KP * slope
        b0 = KP * (lo - slope * umin)
        acts.append(f'    <general name="{jn}"{" " * (w - len(jn))} joint="{jn}"{" " * (w - len(jn))} '
                    f'gainprm="{fmt(gain)}" biasprm="{fmt(b0)} {fmt(-KP)} 0" '
                    f'forcerange="{fmt(FMIN)} {fmt(FMAX)}"/>')

    mapping = []
    for name, axes in per_body:
        if name == "Pelvis" or name in ("L_Hand", "R_Hand"):
            continue
        mapping.append(f"    {name:<16} kept {axes or '-':<4} removed "
                       f"{''.join(a for a in 'xyz' if a not in axes) or '-'}")
    text = f"""<!--{header(order, removed, chr(10).join(mapping))}-->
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
{chr(10).join(lines)}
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
{chr(10).join(acts)}
  </actuator>
</mujoco>
"""
    with open(args.out, "w") as f:
        f.write(text)
    print(f"wrote {args.out}: {len(order)} hinges + root, {len(acts)} actuators, "
          f"{len(SITES)} sites, pelvis at z = {height:.4f} m")


if __name__ == "__main__":
    main()
