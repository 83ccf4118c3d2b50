//! Episode initialisation (thesis section 5.4): `q0` by inverse kinematics on the first
//! frame's sites (damped least squares on MuJoCo site Jacobians, Buss 2004), `v0` by finite
//! differences of IK on the first two frames.
use anyhow::{bail, Result};
use envs::Sim;
use mujoco_rs::prelude::*;
use nalgebra::{DMatrix, DVector};

/// IK settings.
#[derive(Clone, Debug)]
pub struct IkSettings {
    /// Damping λ of `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e`.
    pub damping: f64,
    /// Iterations at most.
    pub max_iters: usize,
    /// Stop when the mean site error falls below this (metres).
    pub tol: f64,
}

impl Default for IkSettings {
    fn default() -> Self {
        Self {
            damping: 0.03,
            max_iters: 200,
            tol: 1e-4,
        }
    }
}

/// The outcome of one IK solve.
#[derive(Clone, Debug)]
pub struct IkResult {
    /// Joint configuration (`nq`).
    pub qpos: Vec<f64>,
    /// Mean site error after the solve (metres).
    pub mean_error: f64,
    /// Largest site error after the solve (metres).
    pub max_error: f64,
    /// Iterations used.
    pub iters: usize,
}

fn site_errors(sim: &Sim, sites: &[usize], targets: &[[f64; 3]]) -> (Vec<f64>, f64, f64) {
    let xpos = sim.data().site_xpos();
    let mut e = Vec::with_capacity(3 * sites.len());
    let (mut sum, mut max) = (0.0, 0.0f64);
    for (s, t) in sites.iter().zip(targets) {
        let d = [t[0] - xpos[*s][0], t[1] - xpos[*s][1], t[2] - xpos[*s][2]];
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        sum += n;
        max = max.max(n);
        e.extend_from_slice(&d);
    }
    (e, sum / sites.len() as f64, max)
}

/// The root orientation facing where a clip's pelvis faces: a yaw about +z taking the
/// model's left (+y when it faces +x, as MuJoCo humanoids do) onto the horizontal direction
/// from the right hip to the left hip. Returns MuJoCo's `(w, x, y, z)`.
pub fn heading_quat(lhip: [f64; 3], rhip: [f64; 3]) -> [f64; 4] {
    let (lx, ly) = (lhip[0] - rhip[0], lhip[1] - rhip[1]);
    if lx.hypot(ly) < 1e-9 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let yaw = ly.atan2(lx) - std::f64::consts::FRAC_PI_2;
    [(0.5 * yaw).cos(), 0.0, 0.0, (0.5 * yaw).sin()]
}

/// Solves for `qpos` placing `sites` at `targets`, starting from `init` (`nq`), keeping hinge
/// and slide joints inside their ranges as a constrained problem ([`constrained_step`]): a
/// joint held at a limit it is pushed against leaves the step to the others. Leaves `sim` at
/// the solution (velocities zeroed).
pub fn solve(
    sim: &mut Sim,
    sites: &[usize],
    targets: &[[f64; 3]],
    init: &[f64],
    s: &IkSettings,
) -> Result<IkResult> {
    let (nq, nv, _, _) = sim.dims();
    if init.len() != nq || sites.len() != targets.len() || sites.is_empty() {
        bail!(
            "ik: init has {} values for nq = {nq}, {} sites for {} targets",
            init.len(),
            sites.len(),
            targets.len()
        );
    }
    let m = sim.model().clone();
    sim.data_mut().qpos_mut().copy_from_slice(init);
    sim.data_mut().qvel_mut().fill(0.0);
    let mut iters = 0;
    let lambda2 = s.damping * s.damping;
    let limits = dof_limits(sim);
    loop {
        sim.data_mut().kinematics();
        sim.data_mut().com_pos();
        let (e, mean, max) = site_errors(sim, sites, targets);
        if mean < s.tol || iters >= s.max_iters {
            return Ok(IkResult {
                qpos: sim.data().qpos().to_vec(),
                mean_error: mean,
                max_error: max,
                iters,
            });
        }
        let mut jac = DMatrix::<f64>::zeros(3 * sites.len(), nv);
        for (k, &site) in sites.iter().enumerate() {
            let (jp, _) = sim.data().jac_site(true, false, site);
            for i in 0..3 {
                for j in 0..nv {
                    jac[(3 * k + i, j)] = jp[i * nv + j];
                }
            }
        }
        let e = DVector::from_vec(e);
        let qpos = sim.data().qpos().to_vec();
        let dq = constrained_step(&jac, &e, lambda2, &qpos, &limits)?;
        let mut qpos = qpos;
        m.integrate_pos(&mut qpos, dq.as_slice(), 1.0);
        clamp_into(&limits, &mut qpos);
        sim.data_mut().qpos_mut().copy_from_slice(&qpos);
        iters += 1;
    }
}

/// Per DoF: `(qpos address, lo, hi)` of a limited hinge or slide joint, `None` for the rest.
fn dof_limits(sim: &Sim) -> Vec<Option<(usize, f64, f64)>> {
    let m = sim.model();
    let mut limits = vec![None; sim.dims().1];
    for (j, ((ty, limited), range)) in m
        .jnt_type()
        .iter()
        .zip(m.jnt_limited())
        .zip(m.jnt_range())
        .enumerate()
    {
        let one_dof = matches!(ty, MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE);
        if one_dof && *limited {
            let (qadr, dadr) = (m.jnt_qposadr()[j] as usize, m.jnt_dofadr()[j] as usize);
            limits[dadr] = Some((qadr, range[0], range[1]));
        }
    }
    limits
}

/// The damped least-squares step `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e` (Buss 2004) over the free DoFs:
/// a DoF at a limit whose step points out of its range is held (its column dropped) and the
/// step solved again for the rest, until no held DoF is pushed outwards (an active set of
/// bounds; clamping the full step instead, as before, left a pinned joint taking its share of
/// every step and the others never making up for it).
fn constrained_step(
    jac: &DMatrix<f64>,
    e: &DVector<f64>,
    lambda2: f64,
    qpos: &[f64],
    limits: &[Option<(usize, f64, f64)>],
) -> Result<DVector<f64>> {
    const AT_BOUND: f64 = 1e-9;
    let mut held = vec![false; jac.ncols()];
    loop {
        let mut j = jac.clone();
        for (c, h) in held.iter().enumerate() {
            if *h {
                j.column_mut(c).fill(0.0);
            }
        }
        let jjt = &j * j.transpose() + DMatrix::<f64>::identity(j.nrows(), j.nrows()) * lambda2;
        let Some(y) = jjt.cholesky().map(|c| c.solve(e)) else {
            bail!("ik: J Jᵀ + λ² I is not positive definite")
        };
        let dq = j.transpose() * y;
        let mut more = false;
        for (d, limit) in limits.iter().enumerate() {
            if let (false, Some((adr, lo, hi))) = (held[d], limit) {
                let q = qpos[*adr];
                let outwards =
                    (q <= lo + AT_BOUND && dq[d] < 0.0) || (q >= hi - AT_BOUND && dq[d] > 0.0);
                if outwards {
                    held[d] = true;
                    more = true;
                }
            }
        }
        if !more {
            return Ok(dq);
        }
    }
}

/// Clamps limited hinge/slide joints into their ranges.
pub fn clamp_to_ranges(sim: &Sim, qpos: &mut [f64]) {
    clamp_into(&dof_limits(sim), qpos);
}

fn clamp_into(limits: &[Option<(usize, f64, f64)>], qpos: &mut [f64]) {
    for (adr, lo, hi) in limits.iter().flatten() {
        qpos[*adr] = qpos[*adr].clamp(*lo, *hi);
    }
}

/// `(q0, v0)` for a clip: IK on frame 0 (from `init`), IK on frame 1 warm-started at `q0`,
/// `v0 = (q1 ⊖ q0)/dt`.
pub fn initial_state(
    sim: &mut Sim,
    sites: &[usize],
    frame0: &[[f64; 3]],
    frame1: &[[f64; 3]],
    dt: f64,
    init: &[f64],
    s: &IkSettings,
) -> Result<(IkResult, Vec<f64>)> {
    let r0 = solve(sim, sites, frame0, init, s)?;
    let r1 = solve(sim, sites, frame1, &r0.qpos, s)?;
    let (_, nv, _, _) = sim.dims();
    let mut v0 = vec![0.0; nv];
    sim.model()
        .differentiate_pos_into(dt, &r0.qpos, &r1.qpos, &mut v0);
    Ok((r0, v0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A planar 3-link arm (links 0.5 m, hinges about z) whose shoulder may turn only ±0.1 rad
    /// reaches a tip target that, from the straight pose, pulls hardest on the shoulder: held
    /// at its limit, the elbow and wrist must do the turning. The solve ends within 1 mm with
    /// every joint in range, in 10 iterations (25 allowed); clamping the unconstrained step
    /// instead, as the solver did before, needs 72 to get within 0.1 mm.
    #[test]
    fn ik_reaches_a_target_beyond_a_joint_limit_with_the_other_joints() {
        let link = "<geom type='capsule' fromto='0 0 0 .5 0 0' size='.02'/>";
        let xml = format!(
            "<mujoco><compiler angle='radian'/><worldbody>\
             <body><joint name='shoulder' type='hinge' axis='0 0 1' limited='true' range='-0.1 0.1'/>{link}\
             <body pos='.5 0 0'><joint name='elbow' type='hinge' axis='0 0 1' limited='true' range='-2.5 2.5'/>{link}\
             <body pos='.5 0 0'><joint name='wrist' type='hinge' axis='0 0 1' limited='true' range='-2.5 2.5'/>{link}\
             <site name='tip' pos='.5 0 0'/></body></body></body></worldbody></mujoco>"
        );
        let mut sim = Sim::from_xml_string(&xml).unwrap();
        let tip = sim.id(MjtObjBase::mjOBJ_SITE, "tip").unwrap();
        let target = [0.6, 0.9, 0.0];
        let r = solve(
            &mut sim,
            &[tip],
            &[target],
            &[0.0; 3],
            &IkSettings {
                max_iters: 25,
                ..IkSettings::default()
            },
        )
        .unwrap();
        assert!(
            r.max_error < 1e-3,
            "tip {:.4} m from the target: {r:?}",
            r.max_error
        );
        let ranges = [(-0.1, 0.1), (-2.5, 2.5), (-2.5, 2.5)];
        for (q, (lo, hi)) in r.qpos.iter().zip(ranges) {
            assert!((lo..=hi).contains(q), "{:?} outside its range", r.qpos);
        }
        assert!(
            (r.qpos[0] - 0.1).abs() < 1e-9,
            "the shoulder rests on its limit: {:?}",
            r.qpos
        );
    }

    /// A 2-link arm (links 0.5 m) whose target needs the shoulder at 0.6 rad, beyond its 0.1
    /// limit: the solve rests the shoulder on the limit and points the elbow at the target,
    /// the closest reachable tip, `|t − p₁| − 0.5` from it (p₁ the elbow at shoulder 0.1).
    #[test]
    fn ik_on_a_two_link_arm_stops_at_the_closest_point_inside_the_limits() {
        let link = "<geom type='capsule' fromto='0 0 0 .5 0 0' size='.02'/>";
        let xml = format!(
            "<mujoco><compiler angle='radian'/><worldbody>\
             <body><joint type='hinge' axis='0 0 1' limited='true' range='-0.1 0.1'/>{link}\
             <body pos='.5 0 0'><joint type='hinge' axis='0 0 1' limited='true' range='-2.5 2.5'/>{link}\
             <site name='tip' pos='.5 0 0'/></body></body></worldbody></mujoco>"
        );
        let mut sim = Sim::from_xml_string(&xml).unwrap();
        let tip = sim.id(MjtObjBase::mjOBJ_SITE, "tip").unwrap();
        let target = [0.5 * 0.6f64.cos() * 2.0, 0.5 * 0.6f64.sin() * 2.0, 0.0];
        let r = solve(
            &mut sim,
            &[tip],
            &[target],
            &[0.0; 2],
            &IkSettings::default(),
        )
        .unwrap();
        let p1 = [0.5 * 0.1f64.cos(), 0.5 * 0.1f64.sin()];
        let (dx, dy) = (target[0] - p1[0], target[1] - p1[1]);
        let closest = dx.hypot(dy) - 0.5;
        assert!(
            (r.qpos[0] - 0.1).abs() < 1e-9,
            "shoulder on its limit: {:?}",
            r.qpos
        );
        let elbow = dy.atan2(dx) - 0.1;
        assert!(
            (r.qpos[1] - elbow).abs() < 1e-3,
            "elbow {elbow} expected: {:?}",
            r.qpos
        );
        assert!(
            (r.max_error - closest).abs() < 1e-4,
            "error {} against the closest {closest}",
            r.max_error
        );
    }

    /// Hips along −x (left hip at −x): the pelvis faces +y, a +90° yaw; along +y: no turn.
    #[test]
    fn heading_follows_the_hips() {
        let q = heading_quat([-0.1, 0.0, 1.0], [0.1, 0.0, 1.0]);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(
            (q[0] - h).abs() < 1e-12 && (q[3] - h).abs() < 1e-12,
            "{q:?}"
        );
        let q = heading_quat([0.0, 0.1, 1.0], [0.0, -0.1, 0.9]);
        assert!((q[0] - 1.0).abs() < 1e-12 && q[3].abs() < 1e-12, "{q:?}");
    }
}
