#!/usr/bin/env python3
"""Validate envs/assets/simple_humanoid.xml against table C.1 and the CMU clips.

Needs the Python `mujoco` and `numpy` packages, e.g.
    python3 -m venv /tmp/mjvenv && /tmp/mjvenv/bin/pip install mujoco==3.17.0 numpy
    /tmp/mjvenv/bin/python scripts/check_humanoid.py

Checks: model sizes and joint/actuator/site order; actuator gain/bias/forcerange and joint
stiffness/damping/range against the csv; for each clip, first-frame qpos -> tracking sites vs the
first key's mpos; first-frame hinge angles vs joint ranges; a 2 s hold simulation (position targets
= first-frame angles) and a random-control run for numerical stability. Exits 1 on failure.

Also prints, per clip, a lower bound on the largest first-frame site error that ANY pose of the
model can reach (issue 30 item 3): two sites whose distance the model cannot make equal to the
clip's distance d_clip, whatever the joints, leave at least (gap)/2 on one of the two. The range
of each pair's distance is exact for pairs on one rigid chain (no hinge between them) and a
41-point-per-hinge grid over the hinges between them for pairs up to 3 hinges apart (the grid
can only under-state the range's ends by its resolution, so the bound is good to ~1 mm).
Pairs more than 3 hinges apart are left out (they only weaken the bound).
"""
import argparse
import functools
import csv
import glob
import math
import os
import sys
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

HINGES = ("abdomen_z abdomen_y abdomen_x "
          "right_hip_x right_hip_z right_hip_y right_knee right_ankle_y right_ankle_x "
          "left_hip_x left_hip_z left_hip_y left_knee left_ankle_y left_ankle_x "
          "right_shoulder1 right_shoulder2 right_elbow left_shoulder1 left_shoulder2 left_elbow").split()
# mocap order of the clips' mpos (see shared/motions/cmu/README.md)
SITES = ["pelvis", "head", "ltoe", "rtoe", "lheel", "rheel", "lknee", "rknee", "lhand", "rhand",
         "lelbow", "relbow", "lshoulder", "rshoulder", "lhip", "rhip"]

# failure thresholds for the site check. MJPC's own model with these clips gives clip means of
# 2-5 cm and single-site maxima up to ~9 cm (the elbows, a retargeting residual), so these only
# catch real modelling errors (a mirrored axis puts a hand ~0.5 m off).
MAX_CLIP_MEAN = 0.07
MAX_SITE_ERR = 0.15
RANGE_TOL = 0.05  # rad; first-frame angles this far outside a range count as a violation


def table_c1(path):
    """joint group key (e.g. 'hip_x', 'knee') -> dict of table C.1 values, ranges in rad."""
    with open(path) as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    out = {}
    for r in rows:
        key = r["joint"] + ("_" + r["axis"] if r["axis"] != "-" else "")
        out[key] = dict(stiffness=float(r["stiffness"]), damping=float(r["damping"]),
                        qmin=math.radians(float(r["qmin_deg"])),
                        qmax=math.radians(float(r["qmax_deg"])),
                        kp=float(r["kp"]), fmin=float(r["fmin"]), fmax=float(r["fmax"]))
    return out


def group_of(joint):
    return joint.replace("right_", "").replace("left_", "")


def first_key(path):
    key = ET.parse(path).getroot().find("keyframe").find("key")
    arr = lambda a: np.array(key.get(a).split(), dtype=float)
    return key.get("name"), arr("qpos"), arr("qvel"), arr("mpos").reshape(-1, 3)


def pair_distance_ranges(m, sid, max_hinges=3, grid=41):
    """{(i, j): (min, max)} of the distance between sites sid[i], sid[j] over the joint ranges,
    for pairs at most `max_hinges` hinges apart (the free joint moves both sites alike)."""
    def chain(body):
        out = []
        while body > 0:
            out.append(body)
            body = m.body_parentid[body]
        return set(out)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    hinge_all = [k for k in range(m.njnt) if m.jnt_type[k] == mujoco.mjtJoint.mjJNT_HINGE]

    @functools.lru_cache(maxsize=None)
    def site_on_axis(k, site):
        # the site lies on hinge k's axis in every one of a few random poses
        for _ in range(5):
            d.qpos[:] = m.qpos0
            for h in hinge_all:
                d.qpos[m.jnt_qposadr[h]] = rng.uniform(*m.jnt_range[h])
            mujoco.mj_kinematics(m, d)
            r = d.site_xpos[site] - d.xanchor[k]
            if np.linalg.norm(np.cross(r, d.xaxis[k])) >= 1e-9:
                return False
        return True

    def on_axis(k, pair):
        # a hinge whose axis runs through one of the two sites (e.g. a shoulder site at the
        # shoulder's own joints) cannot change their distance
        return any(site_on_axis(k, s) for s in pair)

    out = {}
    for i in range(len(sid)):
        for j in range(i + 1, len(sid)):
            ca, cb = chain(m.site_bodyid[sid[i]]), chain(m.site_bodyid[sid[j]])
            hinges = [k for k in range(m.njnt) if m.jnt_bodyid[k] in (ca ^ cb)
                      and m.jnt_type[k] == mujoco.mjtJoint.mjJNT_HINGE
                      and not on_axis(k, (sid[i], sid[j]))]
            if len(hinges) > max_hinges:
                continue
            axes = np.meshgrid(*[np.linspace(*m.jnt_range[k], grid) for k in hinges], indexing="ij")
            points = np.stack([a.ravel() for a in axes], axis=1) if hinges else np.zeros((1, 0))
            dist = np.empty(len(points))
            for n, q in enumerate(points):
                d.qpos[:] = m.qpos0
                d.qpos[[m.jnt_qposadr[k] for k in hinges]] = q
                mujoco.mj_kinematics(m, d)
                dist[n] = np.linalg.norm(d.site_xpos[sid[i]] - d.site_xpos[sid[j]])
            out[(i, j)] = (dist.min(), dist.max())
    return out


def hold_ctrl(m, q_hinge):
    """invert q_target = qmin + slope*(u - umin) per actuator, clipped to the ctrl range."""
    u = np.zeros(m.nu)
    for i in range(m.nu):
        j = m.actuator_trnid[i, 0]
        qmin, qmax = m.jnt_range[j]
        umin, umax = m.actuator_ctrlrange[i]
        slope = (qmax - qmin) / (umax - umin)
        u[i] = np.clip((q_hinge[m.jnt_qposadr[j] - 7] - qmin) / slope + umin, umin, umax)
    return u


def simulate(m, qpos, qvel, ctrl_fn, seconds):
    """step from (qpos, qvel); returns (data, n_steps_done, problem string or None)."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    d.qvel[:] = qvel
    u0 = ctrl_fn(0)
    d.ctrl[:] = u0
    d.act[:] = u0  # start the filters at their targets so the servos do not jerk at t=0
    mujoco.mj_forward(m, d)
    n = int(round(seconds / m.opt.timestep))
    for k in range(n):
        d.ctrl[:] = ctrl_fn(k)
        mujoco.mj_step(m, d)
        warn = [mujoco.mjtWarning(w).name for w in range(len(d.warning)) if d.warning[w].number > 0]
        if not np.all(np.isfinite(d.qpos)) or not np.all(np.isfinite(d.qvel)) or warn:
            return d, k + 1, f"step {k + 1}: nonfinite state or warnings {warn}"
        if np.abs(d.qvel).max() > 1e3:
            return d, k + 1, f"step {k + 1}: |qvel| {np.abs(d.qvel).max():.3g} (blow-up)"
    return d, n, None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=os.path.join(ROOT, "envs/assets/simple_humanoid.xml"))
    ap.add_argument("--clips", default=os.path.join(ROOT, "..", "shared/motions/cmu"),
                    help="folder of MJPC keyframe xml files")
    ap.add_argument("--table", default=os.path.join(ROOT, "..", "shared/thesis/table_c1_simplehumanoid.csv"))
    args = ap.parse_args()
    # the project's shared/ may sit beside or inside the checkout
    for attr, rel in (("clips", "shared/motions/cmu"), ("table", "shared/thesis/table_c1_simplehumanoid.csv")):
        if not os.path.exists(getattr(args, attr)) and os.path.exists(os.path.join(ROOT, rel)):
            setattr(args, attr, os.path.join(ROOT, rel))

    failures = []
    fail = lambda msg: (failures.append(msg), print("FAIL:", msg))

    m = mujoco.MjModel.from_xml_path(args.model)
    name = lambda t, i: mujoco.mj_id2name(m, t, i)
    J, A, S = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_SITE
    print(f"model: {args.model}")
    print(f"mujoco {mujoco.__version__}  nq={m.nq} nv={m.nv} nu={m.nu} na={m.na} "
          f"timestep={m.opt.timestep:.13g} integrator={mujoco.mjtIntegrator(m.opt.integrator).name} "
          f"total mass={m.body_subtreemass[0]:.4f} kg")
    joints = [name(J, i) for i in range(m.njnt)]
    acts = [name(A, i) for i in range(m.nu)]
    sites = [name(S, i) for i in range(m.nsite)]
    print("joints   :", " ".join(joints))
    print("actuators:", " ".join(acts))
    print("sites    :", " ".join(sites))

    # ---- structure ----
    if (m.nq, m.nv, m.nu, m.na) != (28, 27, 21, 21):
        fail(f"sizes nq,nv,nu,na = {(m.nq, m.nv, m.nu, m.na)}, want (28, 27, 21, 21)")
    if m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or joints[0] != "root":
        fail("joint 0 is not the free joint 'root'")
    if joints[1:] != HINGES:
        fail("hinge order differs from the dm_control order")
    if any(m.jnt_type[i] != mujoco.mjtJoint.mjJNT_HINGE for i in range(1, m.njnt)):
        fail("non-hinge joint after root")
    if [joints[m.actuator_trnid[i, 0]] for i in range(m.nu)] != HINGES or acts != HINGES:
        fail("actuators are not one per hinge in joint order / named like the joints")
    missing = [s for s in SITES if f"tracking[{s}]" not in sites]
    if missing:
        fail(f"missing tracking sites {missing}")
    if abs(m.opt.timestep - 1 / 60) > 1e-12:
        fail(f"timestep {m.opt.timestep} != 1/60")

    # ---- joint and actuator parameters vs table C.1 / section C.3 ----
    tab = table_c1(args.table)
    bad = []
    for i, jn in enumerate(HINGES):
        if jn not in joints:
            continue
        j, t = joints.index(jn), tab[group_of(jn)]
        dof = m.jnt_dofadr[j]
        slope = (t["qmax"] - t["qmin"]) / 2.0
        want = dict(range=(t["qmin"], t["qmax"]), stiffness=t["stiffness"], damping=t["damping"],
                    gain=t["kp"] * slope, bias=(t["kp"] * (t["qmin"] + slope), -t["kp"], 0.0),
                    force=(t["fmin"], t["fmax"]))
        got = dict(range=tuple(m.jnt_range[j]), stiffness=m.jnt_stiffness[j], damping=m.dof_damping[dof],
                   gain=m.actuator_gainprm[i, 0], bias=tuple(m.actuator_biasprm[i, :3]),
                   force=tuple(m.actuator_forcerange[i]))
        for k in want:
            if not np.allclose(want[k], got[k], rtol=1e-8, atol=1e-7):
                bad.append(f"{jn}.{k}: {got[k]} != {want[k]}")
        if not (m.actuator_dyntype[i] == mujoco.mjtDyn.mjDYN_FILTER and abs(m.actuator_dynprm[i, 0] - 0.03) < 1e-12
                and m.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_AFFINE and m.actuator_ctrllimited[i]
                and m.actuator_forcelimited[i] and tuple(m.actuator_ctrlrange[i]) == (-1.0, 1.0)):
            bad.append(f"{jn}: actuator type/limits")
    for b in bad:
        fail("table C.1: " + b)
    if not bad:
        print("table C.1 stiffness/damping/ranges and C.3 gain/bias/forcerange: all 21 joints match")

    # ---- clips: first-frame qpos vs mocap sites ----
    sid = [mujoco.mj_name2id(m, S, f"tracking[{s}]") for s in SITES]
    clips = sorted(glob.glob(os.path.join(args.clips, "*.xml")))
    if not clips:
        fail(f"no clips in {args.clips}")
    d = mujoco.MjData(m)
    per_site, frames, first_mpos = [], [], {}
    print(f"\nsite error, first frame (m)  {'mean':>7s} {'max':>7s}  worst site")
    for path in clips:
        kname, qpos, qvel, mpos = first_key(path)
        frames.append((os.path.basename(path), kname, qpos, qvel))
        first_mpos[kname] = mpos[:len(SITES)]
        d.qpos[:] = qpos
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        err = np.linalg.norm(d.site_xpos[sid] - mpos[:len(SITES)], axis=1)
        per_site.append(err)
        print(f"  {kname:26s} {err.mean():7.4f} {err.max():7.4f}  {SITES[err.argmax()]}")
        if err.mean() > MAX_CLIP_MEAN or err.max() > MAX_SITE_ERR:
            fail(f"{kname}: site error mean {err.mean():.3f} / max {err.max():.3f} m too large")
    per_site = np.array(per_site)
    print("per site over clips (mean / max, m):")
    for s, col in zip(SITES, per_site.T):
        print(f"  {s:10s} {col.mean():.4f} / {col.max():.4f}")
    print(f"all sites, all clips: mean {per_site.mean():.4f}  max {per_site.max():.4f}")

    # ---- first-frame angles vs ranges ----
    print(f"\nfirst-frame hinge angles outside joint ranges (rad; > {RANGE_TOL} counts as violation):")
    nviol = 0
    for fname, kname, qpos, _ in frames:
        for jn in HINGES:
            j = joints.index(jn)
            q = qpos[m.jnt_qposadr[j]]
            lo, hi = m.jnt_range[j]
            out = max(lo - q, q - hi, 0.0)
            if out > 0:
                tag = "VIOLATION" if out > RANGE_TOL else "near"
                nviol += out > RANGE_TOL
                print(f"  {kname:26s} {jn:16s} q={q:+.4f}  range [{lo:+.4f}, {hi:+.4f}]  by {out:.4f}  {tag}")
    print(f"  {nviol} violation(s)")

    # ---- lower bound on the first-frame max site error of any pose ----
    print("\nlower bound on the first-frame max site error of any pose (pairs whose distance the model cannot match):")
    ranges = pair_distance_ranges(m, sid)
    for kname, mpos in first_mpos.items():
        worst = (0.0, None)
        for (a, b), (lo_d, hi_d) in ranges.items():
            dc = np.linalg.norm(mpos[a] - mpos[b])
            gap = max(lo_d - dc, dc - hi_d, 0.0)
            if gap > worst[0]:
                worst = (gap, f"{SITES[a]}-{SITES[b]}: clip {dc:.3f} m, model [{lo_d:.3f}, {hi_d:.3f}]")
        print(f"  {kname:26s} >= {worst[0] / 2:.4f}  ({worst[1]})")

    # ---- simulation ----
    # The servos hold the angles but nothing balances the body, so it topples like a statue;
    # the fall is reported, not judged. Failure here means numerical trouble only.
    print("\nhold simulation, 2 s (ctrl = act = first-frame targets; no balance control, so falling is expected):")
    for fname, kname, qpos, qvel in frames:
        u = hold_ctrl(m, qpos[7:])
        for label, v in (("qvel=0", np.zeros(m.nv)), ("key qvel", qvel)):
            dd, n, prob = simulate(m, qpos, v, lambda k: u, 2.0)
            pz0 = qpos[2]
            pel = dd.site_xpos[sid[0]][2]
            d.qpos[:] = qpos
            mujoco.mj_forward(m, d)
            pel0 = d.site_xpos[sid[0]][2]
            status = prob or "ok"
            dq = np.abs(dd.qpos[7:] - qpos[7:]).max()
            print(f"  {kname:26s} {label:8s} steps={n:3d} pelvis z {pel0:.3f} -> {pel:.3f} "
                  f"(fell {pel0 - pel:+.3f} m)  root z {pz0:.3f} -> {dd.qpos[2]:.3f}  "
                  f"max|q-q0| {dq:.3f} rad  {status}")
            if prob:
                fail(f"{kname} hold ({label}): {prob}")

    rng = np.random.default_rng(0)
    ctrls = rng.uniform(-1, 1, size=(int(round(5 / m.opt.timestep)), m.nu))
    q0 = m.qpos0.copy()
    _, n, prob = simulate(m, q0, np.zeros(m.nv), lambda k: ctrls[k], 5.0)
    print(f"random ctrl (new uniform [-1,1] every step), 5 s from the zero pose: steps={n} {prob or 'ok'}")
    if prob:
        fail(f"random-control run: {prob}")

    print("\nRESULT:", "FAIL (%d)" % len(failures) if failures else "PASS")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
