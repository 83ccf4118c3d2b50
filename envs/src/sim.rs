//! MuJoCo model loading and stepping, with load errors and simulation warnings as typed errors.
//!
//! One [`Sim`] owns an `Arc<MjModel>` and one `MjData`. For parallel rollouts share the model
//! (`MjModel` is `Sync`) and give each worker its own data: [`Sim::fork`].
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mujoco_rs::prelude::*;

/// Errors from MuJoCo.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The MJCF file does not exist or cannot be read.
    #[error("MJCF file {path}: cannot be read: {reason}")]
    Unreadable {
        /// File path.
        path: PathBuf,
        /// OS error.
        reason: String,
    },
    /// MuJoCo rejected the model (its compiler message names the element and line).
    #[error("MJCF file {path}: MuJoCo could not load it: {message}")]
    Load {
        /// File path (or `<string>`).
        path: PathBuf,
        /// MuJoCo's message.
        message: String,
    },
    /// A name the code needs is not in the model.
    #[error("MJCF model {model}: no {kind} named '{name}'")]
    MissingName {
        /// Model name.
        model: String,
        /// "joint", "site", ...
        kind: &'static str,
        /// The missing name.
        name: String,
    },
    /// A number the model holds is not finite, or a range is reversed: MuJoCo compiles some
    /// of these with warnings only, and the planners' clamps and gains would then panic or
    /// silently track nothing.
    #[error("MJCF model {model}: {element} '{name}' has {attribute} = {value} as compiled (expected {expected})")]
    BadNumber {
        /// Model name.
        model: String,
        /// MJCF element: `joint`, `actuator`, `body`, `option`.
        element: &'static str,
        /// The element's name (or `#id` when unnamed).
        name: String,
        /// The attribute, e.g. `biasprm`, `ctrlrange`.
        attribute: &'static str,
        /// What it holds.
        value: String,
        /// The expected form.
        expected: &'static str,
    },
    /// MuJoCo raised a warning that means the state is no longer trustworthy
    /// (bad qpos/qvel/qacc: it resets the data when this happens).
    #[error("simulation became unstable at t = {time:.4} s: MuJoCo warning {warning}")]
    Unstable {
        /// Simulated time.
        time: f64,
        /// Warning name.
        warning: &'static str,
    },
}

/// Warnings that make a step's result meaningless (indices of `mjtWarning`, from the enum:
/// their numbers moved between MuJoCo versions, and literal 4, 5, 6 once read BADQVEL,
/// BADQACC and BADCTRL under the wrong names and missed BADQPOS).
const FATAL_WARNINGS: [(usize, &str); 3] = [
    (MjtWarning::mjWARN_BADQPOS as usize, "mjWARN_BADQPOS"),
    (MjtWarning::mjWARN_BADQVEL as usize, "mjWARN_BADQVEL"),
    (MjtWarning::mjWARN_BADQACC as usize, "mjWARN_BADQACC"),
];

/// Refuses a model whose numbers the code relies on are not finite or out of order: the
/// timestep (> 0), joint ranges where limited (lo ≤ hi), stiffness, damping and armature
/// (≥ 0), body masses and inertias (≥ 0), actuator gains, biases, dynamics parameters and
/// gears, and control and force ranges where limited (lo ≤ hi). The first bad one is named.
pub fn check_numbers(m: &MjModel, model: &str) -> Result<(), SimError> {
    let bad = |element, kind, id: usize, attribute, value: &[f64], expected| SimError::BadNumber {
        model: model.to_string(),
        element,
        name: m
            .id_to_name(kind, id)
            .filter(|n| !n.is_empty())
            .map_or_else(|| format!("#{id}"), str::to_string),
        attribute,
        value: format_numbers(value),
        expected,
    };
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    let range = |v: &[f64; 2]| finite(v) && v[0] <= v[1];
    let nonneg = |v: &[f64]| v.iter().all(|x| x.is_finite() && *x >= 0.0);
    let dt = m.ffi().opt.timestep;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(SimError::BadNumber {
            model: model.to_string(),
            element: "option",
            name: "option".into(),
            attribute: "timestep",
            value: format_numbers(&[dt]),
            expected: "a finite number > 0",
        });
    }
    let joint = MjtObjBase::mjOBJ_JOINT;
    for (j, (r, limited)) in m.jnt_range().iter().zip(m.jnt_limited()).enumerate() {
        if *limited && !range(r) {
            return Err(bad("joint", joint, j, "range", r, "finite lo <= hi"));
        }
        if !nonneg(&[m.jnt_stiffness()[j]]) {
            return Err(bad(
                "joint",
                joint,
                j,
                "stiffness",
                &[m.jnt_stiffness()[j]],
                "finite >= 0",
            ));
        }
    }
    let dof_joint = m.dof_jntid();
    for (d, (damping, armature)) in m.dof_damping().iter().zip(m.dof_armature()).enumerate() {
        let j = dof_joint[d] as usize;
        for (attribute, v) in [("damping", damping), ("armature", armature)] {
            if !nonneg(&[*v]) {
                return Err(bad("joint", joint, j, attribute, &[*v], "finite >= 0"));
            }
        }
    }
    let body = MjtObjBase::mjOBJ_BODY;
    for (b, (mass, inertia)) in m.body_mass().iter().zip(m.body_inertia()).enumerate() {
        if !nonneg(&[*mass]) {
            return Err(bad("body", body, b, "mass", &[*mass], "finite >= 0"));
        }
        if !nonneg(inertia) {
            return Err(bad("body", body, b, "inertia", inertia, "finite >= 0"));
        }
    }
    let act = MjtObjBase::mjOBJ_ACTUATOR;
    for a in 0..m.ffi().nu as usize {
        let params: [(&'static str, &[f64]); 4] = [
            ("gainprm", &m.actuator_gainprm()[a]),
            ("biasprm", &m.actuator_biasprm()[a]),
            ("dynprm", &m.actuator_dynprm()[a]),
            ("gear", &m.actuator_gear()[a]),
        ];
        for (attribute, v) in params {
            if !finite(v) {
                return Err(bad("actuator", act, a, attribute, v, "finite numbers"));
            }
        }
        let ranges = [
            (
                "ctrlrange",
                m.actuator_ctrllimited()[a],
                &m.actuator_ctrlrange()[a],
            ),
            (
                "forcerange",
                m.actuator_forcelimited()[a],
                &m.actuator_forcerange()[a],
            ),
        ];
        for (attribute, limited, r) in ranges {
            if limited && !range(r) {
                return Err(bad("actuator", act, a, attribute, r, "finite lo <= hi"));
            }
        }
    }
    Ok(())
}

/// Numbers as MJCF writes them, space-separated.
fn format_numbers(v: &[f64]) -> String {
    v.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(" ")
}

/// A MuJoCo model with one data instance.
pub struct Sim {
    model: Arc<MjModel>,
    data: MjData<Arc<MjModel>>,
    /// A copy of `model` with other solver settings that [`Sim::transition_fd`] runs on
    /// ([`Sim::set_fd_solver_iterations`]); same sizes, so `data` fits it.
    fd_model: Option<Arc<MjModel>>,
    warnings_seen: [i32; 3],
    name: String,
}

impl Sim {
    /// Loads an MJCF file (includes resolve relative to it).
    pub fn from_xml(path: impl AsRef<Path>) -> Result<Self, SimError> {
        let path = path.as_ref();
        if let Err(e) = std::fs::metadata(path) {
            return Err(SimError::Unreadable {
                path: path.to_path_buf(),
                reason: e.to_string(),
            });
        }
        let model = MjModel::from_xml(path).map_err(|e| SimError::Load {
            path: path.to_path_buf(),
            message: load_message(e),
        })?;
        check_numbers(&model, &path.display().to_string())?;
        let mut sim = Self::from_model(Arc::new(model));
        sim.name = path.display().to_string();
        Ok(sim)
    }

    /// Loads MJCF from a string (assets by file name are not available).
    pub fn from_xml_string(xml: &str) -> Result<Self, SimError> {
        let model = MjModel::from_xml_string(xml).map_err(|e| SimError::Load {
            path: PathBuf::from("<string>"),
            message: load_message(e),
        })?;
        check_numbers(&model, "<string>")?;
        Ok(Self::from_model(Arc::new(model)))
    }

    /// A sim over an already loaded model.
    pub fn from_model(model: Arc<MjModel>) -> Self {
        let data = MjData::new(model.clone());
        Self {
            model,
            data,
            fd_model: None,
            warnings_seen: [0; 3],
            name: "<model>".into(),
        }
    }

    /// A new data instance on the same model, with this sim's state copied in.
    pub fn fork(&self) -> Self {
        let mut other = Self::from_model(self.model.clone());
        other.name = self.name.clone();
        other.fd_model = self.fd_model.clone();
        other.set_state(&self.state());
        other
    }

    /// Where the model came from (file path, or `<model>`).
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The shared model.
    pub fn model(&self) -> &Arc<MjModel> {
        &self.model
    }
    /// The data (read-only).
    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }
    /// The data, for direct writes (ctrl, qpos, ...).
    pub fn data_mut(&mut self) -> &mut MjData<Arc<MjModel>> {
        &mut self.data
    }
    /// Physics timestep in seconds.
    pub fn timestep(&self) -> f64 {
        self.model.ffi().opt.timestep
    }
    /// Simulated time.
    pub fn time(&self) -> f64 {
        self.data.ffi().time
    }
    /// (nq, nv, nu, na).
    pub fn dims(&self) -> (usize, usize, usize, usize) {
        let m = self.model.ffi();
        (m.nq as usize, m.nv as usize, m.nu as usize, m.na as usize)
    }

    /// Id of a named object, or a [`SimError::MissingName`].
    pub fn id(&self, kind: MjtObjBase, name: &str) -> Result<usize, SimError> {
        self.model
            .name_to_id(kind, name)
            .ok_or_else(|| SimError::MissingName {
                model: self.name.clone(),
                kind: obj_kind_name(kind),
                name: name.to_string(),
            })
    }

    /// Resets to the model's default state (qpos0, zero velocity, time 0).
    pub fn reset(&mut self) {
        self.data.reset();
        self.warnings_seen = self.fatal_warning_counts();
        self.data.forward();
    }

    /// Full physics state: `[time, qpos, qvel, act]`.
    pub fn state(&self) -> Vec<f64> {
        let mut s = Vec::with_capacity(
            1 + self.data.qpos().len() + self.data.qvel().len() + self.data.act().len(),
        );
        s.push(self.time());
        s.extend_from_slice(self.data.qpos());
        s.extend_from_slice(self.data.qvel());
        s.extend_from_slice(self.data.act());
        s
    }

    /// Restores a state written by [`Sim::state`] and recomputes derived quantities.
    ///
    /// # Panics
    /// If `state.len()` is not `1 + nq + nv + na`.
    pub fn set_state(&mut self, state: &[f64]) {
        let (nq, nv, _, na) = self.dims();
        assert_eq!(state.len(), 1 + nq + nv + na, "state length");
        self.load_state(state);
        self.data.forward();
    }

    /// Sets `ctrl` and advances `n` physics steps; fails if MuJoCo flagged instability.
    pub fn step(&mut self, ctrl: &[f64], n: usize) -> Result<(), SimError> {
        self.data.ctrl_mut().copy_from_slice(ctrl);
        for _ in 0..n {
            self.data.step();
        }
        self.check_warnings()
    }

    /// Restores `[time, qpos, qvel, act]` without recomputing anything (for rollouts that step
    /// right after).
    pub fn load_state(&mut self, state: &[f64]) {
        let (nq, nv, _, _) = self.dims();
        // the wrapper's slices are exactly nq/nv/na long
        self.data.set_time(state[0]);
        self.data.qpos_mut().copy_from_slice(&state[1..1 + nq]);
        self.data
            .qvel_mut()
            .copy_from_slice(&state[1 + nq..1 + nq + nv]);
        self.data.act_mut().copy_from_slice(&state[1 + nq + nv..]);
    }

    /// Writes `[time, qpos, qvel, act]` into `out` (length `1 + nq + nv + na`).
    pub fn read_state(&self, out: &mut [f64]) {
        let (nq, nv, _, _) = self.dims();
        out[0] = self.time();
        out[1..1 + nq].copy_from_slice(self.data.qpos());
        out[1 + nq..1 + nq + nv].copy_from_slice(self.data.qvel());
        out[1 + nq + nv..].copy_from_slice(self.data.act());
    }

    /// `mj_step1` with `ctrl`: everything up to the integration, so site positions and
    /// Jacobian inputs are those of the current state. Finish with [`Sim::step2`].
    pub fn step1(&mut self, ctrl: &[f64]) {
        self.data.ctrl_mut().copy_from_slice(ctrl);
        self.data.step1();
    }

    /// `mj_step2`: integrates the step begun by [`Sim::step1`].
    pub fn step2(&mut self) -> Result<(), SimError> {
        self.data.step2();
        self.check_warnings()
    }

    /// Positions and the quantities site Jacobians need (`mj_kinematics` + `mj_comPos`).
    pub fn kinematics(&mut self) {
        self.data.kinematics();
        self.data.com_pos();
    }

    /// The lowest world z of the bodies' colliding geoms (not the world's own, e.g. the floor)
    /// at the current positions (call [`Sim::kinematics`] first), or `None` without any:
    /// spheres, capsules, ellipsoids, cylinders, boxes and meshes (their vertices) exactly,
    /// other types (height fields, SDFs) by their bounding box. Clips are put on the floor by it (`track`'s `floor_align`).
    pub fn lowest_point(&self) -> Option<f64> {
        let m = &*self.model;
        let (pos, mat) = (self.data.geom_xpos(), self.data.geom_xmat());
        let mut lowest: Option<f64> = None;
        for g in 0..m.ffi().ngeom as usize {
            if m.geom_bodyid()[g] == 0 || (m.geom_contype()[g] | m.geom_conaffinity()[g]) == 0 {
                continue;
            }
            let s = m.geom_size()[g];
            // row z of the geom's frame: how far each local axis reaches down
            let rz = [mat[g][6], mat[g][7], mat[g][8]];
            let z = match m.geom_type()[g] {
                MjtGeomBase::mjGEOM_SPHERE => pos[g][2] - s[0],
                MjtGeomBase::mjGEOM_CAPSULE => pos[g][2] - rz[2].abs() * s[1] - s[0],
                MjtGeomBase::mjGEOM_CYLINDER => {
                    pos[g][2] - rz[2].abs() * s[1] - s[0] * rz[0].hypot(rz[1])
                }
                MjtGeomBase::mjGEOM_ELLIPSOID => {
                    pos[g][2] - (0..3).map(|i| (rz[i] * s[i]).powi(2)).sum::<f64>().sqrt()
                }
                MjtGeomBase::mjGEOM_BOX => {
                    pos[g][2] - (0..3).map(|i| rz[i].abs() * s[i]).sum::<f64>()
                }
                MjtGeomBase::mjGEOM_MESH if m.geom_dataid()[g] >= 0 => {
                    let mesh = m.geom_dataid()[g] as usize;
                    let (adr, n) = (
                        m.mesh_vertadr()[mesh] as usize,
                        m.mesh_vertnum()[mesh] as usize,
                    );
                    let down = |v: &[f32; 3]| (0..3).map(|i| rz[i] * v[i] as f64).sum::<f64>();
                    pos[g][2]
                        + m.mesh_vert()[adr..adr + n]
                            .iter()
                            .map(down)
                            .fold(f64::INFINITY, f64::min)
                }
                _ => {
                    let b = m.geom_aabb()[g];
                    let centre: f64 = (0..3).map(|i| rz[i] * b[i]).sum();
                    pos[g][2] + centre - (0..3).map(|i| rz[i].abs() * b[3 + i]).sum::<f64>()
                }
            };
            lowest = Some(lowest.map_or(z, |l: f64| l.min(z)));
        }
        lowest
    }

    /// Control range `[lo, hi]` of every actuator (`[-inf, inf]` when not limited).
    pub fn ctrl_range(&self) -> Vec<[f64; 2]> {
        let limited = self.model.actuator_ctrllimited();
        self.model
            .actuator_ctrlrange()
            .iter()
            .zip(limited)
            .map(|(r, l)| {
                if *l {
                    *r
                } else {
                    [f64::NEG_INFINITY, f64::INFINITY]
                }
            })
            .collect()
    }

    /// Discrete-time transition Jacobians by finite differences (`mjd_transitionFD`) at the
    /// current state and `ctrl`: `a` is `(2nv+na) × (2nv+na)` and `b` is `(2nv+na) × nu`,
    /// both row-major, in MuJoCo's tangent-space state `[dq, dv, da]`. With `b = None` the
    /// control perturbations are skipped (nu fewer steps; see [`Sim::control_jacobian`]).
    /// The solver warm-starts from `qacc_warmstart` as it is: [`Sim::set_warmstart`] first.
    ///
    /// # Panics
    /// If `a` or `b` has the wrong length.
    pub fn transition_fd(
        &mut self,
        ctrl: &[f64],
        eps: f64,
        centered: bool,
        a: &mut [f64],
        b: Option<&mut [f64]>,
    ) {
        let (_, nv, nu, na) = self.dims();
        let nx = 2 * nv + na;
        assert_eq!(a.len(), nx * nx, "transition_fd: a must be nx*nx");
        let b = match b {
            Some(b) => {
                assert_eq!(b.len(), nx * nu, "transition_fd: b must be nx*nu");
                b.as_mut_ptr()
            }
            None => std::ptr::null_mut(),
        };
        self.data.ctrl_mut().copy_from_slice(ctrl);
        let model = self.fd_model.as_deref().unwrap_or(&self.model);
        // SAFETY: model and data belong together (data was made from this model, or the model
        // is a copy of it with other solver options: the same sizes); the output buffers have
        // the sizes MuJoCo writes (checked above) or are null, which MuJoCo reads as "not
        // requested", as are C and D.
        unsafe {
            mujoco_rs::mujoco_c::mjd_transitionFD(
                model.ffi(),
                self.data.ffi_mut(),
                eps,
                centered,
                a.as_mut_ptr(),
                b,
                std::ptr::null_mut(),
                std::ptr::null_mut(),
            );
        }
    }

    /// Runs [`Sim::transition_fd`]'s solves as MJPC's planners do: `iterations` Newton
    /// iterations from the warm start with tolerance 0 and warm starts on (MJPC sets 1), so
    /// that the centre and every perturbed solve stop after the same iterations (a
    /// tolerance-based exit can stop them after different counts, which the differences then
    /// read as dynamics) and none iterates to convergence. `None`, or a model whose solver is
    /// not Newton (MJPC leaves CG and PGS alone too): the model's own settings. Forks keep it.
    pub fn set_fd_solver_iterations(&mut self, iterations: Option<usize>) {
        self.fd_model = iterations
            .filter(|_| self.model.ffi().opt.solver == MjtSolver::mjSOL_NEWTON as i32)
            .map(|n| {
                let mut m = (*self.model).clone();
                // SAFETY: only solver options change; sizes and pointers stay the copy's own.
                let opt = unsafe { &mut m.ffi_mut().opt };
                opt.iterations = n.clamp(1, i32::MAX as usize) as i32;
                opt.tolerance = 0.0;
                opt.disableflags &= !(MjtDisableBit::mjDSBL_WARMSTART as i32);
                Arc::new(m)
            });
    }

    /// The Newton iterations [`Sim::transition_fd`] runs, where set
    /// ([`Sim::set_fd_solver_iterations`]).
    pub fn fd_solver_iterations(&self) -> Option<usize> {
        self.fd_model
            .as_ref()
            .map(|m| m.ffi().opt.iterations as usize)
    }

    /// A signature of the current contact set: a hash of the sorted geom pairs in contact
    /// (after collision detection, e.g. [`Sim::step1`]); equal sets give equal signatures.
    pub fn contact_signature(&self) -> u64 {
        let mut pairs: Vec<(i32, i32)> = self
            .data
            .contact()
            .iter()
            .map(|c| (c.geom1.min(c.geom2), c.geom1.max(c.geom2)))
            .collect();
        pairs.sort_unstable();
        pairs.dedup();
        // FNV-1a over the pairs
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for (g1, g2) in pairs {
            for v in [g1, g2] {
                for byte in v.to_le_bytes() {
                    h = (h ^ byte as u64).wrapping_mul(0x0100_0000_01b3);
                }
            }
        }
        h
    }

    /// The accelerations of the last forward computation (`qacc`, length nv).
    pub fn qacc(&self) -> &[f64] {
        self.data.qacc()
    }

    /// Sets the constraint solver's warm start (`qacc_warmstart`, length nv): the `qacc` of a
    /// step from this very state makes the solver start at its answer.
    pub fn set_warmstart(&mut self, qacc: &[f64]) {
        self.data.qacc_warmstart_mut().copy_from_slice(qacc);
    }

    /// Zeroes the constraint solver's warm start (a cold, reproducible first solve).
    pub fn clear_warmstart(&mut self) {
        self.data.qacc_warmstart_mut().fill(0.0);
    }

    /// The transition's control Jacobian in closed form, where the model makes it known:
    /// every actuator a first-order filter (`dyntype` `filter` or `filterexact`, one
    /// unclamped activation, `actearly` off), so a control moves only its own next
    /// activation, `∂act'_i/∂ctrl_i = dt/θ_i` (Euler) or `1 − exp(−dt/θ_i)` (exact), and
    /// reaches positions and velocities one step later. Returns, per actuator, the row of
    /// B (in `[dq, dv, da]`) that holds that gain and the gain; `None` for any other model.
    pub fn control_jacobian(&self) -> Option<Vec<(usize, f64)>> {
        let m = &self.model;
        let (_, nv, nu, na) = self.dims();
        if nu == 0 || na != nu {
            return None;
        }
        let dt = self.timestep();
        (0..nu)
            .map(|i| {
                let theta = m.actuator_dynprm()[i][0];
                let gain = match m.actuator_dyntype()[i] {
                    MjtDyn::mjDYN_FILTER => dt / theta,
                    MjtDyn::mjDYN_FILTEREXACT => 1.0 - (-dt / theta).exp(),
                    _ => return None,
                };
                let simple = m.actuator_actnum()[i] == 1
                    && !m.actuator_actearly()[i]
                    && !m.actuator_actlimited()[i]
                    && theta > 0.0;
                simple.then_some((2 * nv + m.actuator_actadr()[i] as usize, gain))
            })
            .collect()
    }

    fn fatal_warning_counts(&self) -> [i32; 3] {
        let w = &self.data.ffi().warning;
        FATAL_WARNINGS.map(|(i, _)| w[i].number)
    }

    fn check_warnings(&mut self) -> Result<(), SimError> {
        let now = self.fatal_warning_counts();
        for (k, (_, name)) in FATAL_WARNINGS.iter().enumerate() {
            if now[k] > self.warnings_seen[k] {
                self.warnings_seen = now;
                return Err(SimError::Unstable {
                    time: self.time(),
                    warning: name,
                });
            }
        }
        Ok(())
    }
}

fn load_message(e: MjModelError) -> String {
    match e {
        MjModelError::LoadFailed(m) => m.trim().to_string(),
        other => format!("{other:?}"),
    }
}

fn obj_kind_name(kind: MjtObjBase) -> &'static str {
    match kind {
        MjtObjBase::mjOBJ_BODY => "body",
        MjtObjBase::mjOBJ_JOINT => "joint",
        MjtObjBase::mjOBJ_GEOM => "geom",
        MjtObjBase::mjOBJ_SITE => "site",
        MjtObjBase::mjOBJ_ACTUATOR => "actuator",
        MjtObjBase::mjOBJ_SENSOR => "sensor",
        _ => "object",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SimpleHumanoid dropped on the floor for 0.3 s with zero controls: a state with
    /// contacts; returns it with its controls.
    fn humanoid_in_contact() -> (Sim, Vec<f64>) {
        let mut sim = Sim::from_xml(crate::assets::path("simple_humanoid.xml")).unwrap();
        sim.reset();
        let ctrl = vec![0.3; sim.dims().2];
        sim.step(&ctrl, 18).unwrap();
        assert!(
            !sim.data().contact().is_empty(),
            "the humanoid touches the floor"
        );
        (sim, ctrl)
    }

    /// [`humanoid_in_contact`] and the `qacc` of a step from its state (the state kept).
    fn humanoid_in_contact_with_qacc() -> (Sim, Vec<f64>, Vec<f64>) {
        let (mut sim, ctrl) = humanoid_in_contact();
        let state = sim.state();
        sim.step1(&ctrl);
        sim.step2().unwrap();
        let qacc = sim.qacc().to_vec();
        sim.load_state(&state);
        (sim, ctrl, qacc)
    }

    /// `(A, B)` at the sim's state with `qacc_warmstart = warm`; the state is left as it was.
    fn jacobians(sim: &mut Sim, ctrl: &[f64], warm: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (_, nv, nu, na) = sim.dims();
        let nx = 2 * nv + na;
        let (mut a, mut b) = (vec![0.0; nx * nx], vec![0.0; nx * nu]);
        let state = sim.state();
        sim.load_state(&state);
        sim.set_warmstart(warm);
        sim.transition_fd(ctrl, 1e-6, false, &mut a, Some(&mut b));
        sim.load_state(&state);
        (a, b)
    }

    fn max_diff(x: &[f64], y: &[f64]) -> f64 {
        x.iter()
            .zip(y)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }

    /// Warm-starting the finite-difference solves from the state's own `qacc` changes A and
    /// B only within the solver's tolerance (the forward difference's own error is ~1e-3).
    #[test]
    fn warm_started_jacobians_agree_with_cold_ones() {
        let (mut sim, ctrl, qacc) = humanoid_in_contact_with_qacc();
        let nv = qacc.len();
        let (a_warm, b_warm) = jacobians(&mut sim, &ctrl, &qacc);
        let (a_cold, b_cold) = jacobians(&mut sim, &ctrl, &vec![0.0; nv]);
        let (da, db) = (max_diff(&a_warm, &a_cold), max_diff(&b_warm, &b_cold));
        eprintln!("warm vs cold: |ΔA| {da:.2e}, |ΔB| {db:.2e}");
        assert!(da < 1e-5 && db < 1e-5, "|ΔA| {da}, |ΔB| {db}");
        assert!(a_warm.iter().any(|&v| v.abs() > 1e-3), "A is not all zero");
    }

    /// MJPC's finite-difference solver (one Newton iteration from the nominal `qacc`,
    /// tolerance 0) gives the converged solver's A and B within the forward difference's own
    /// error in a contact state, forks keep it, `None` restores the model's settings, and
    /// with no warm start one iteration is not enough (so the setting does take effect).
    #[test]
    fn one_newton_iteration_jacobians_agree_with_converged_ones() {
        let (mut sim, ctrl, qacc) = humanoid_in_contact_with_qacc();
        let nv = qacc.len();
        let (a_conv, b_conv) = jacobians(&mut sim, &ctrl, &qacc);
        sim.set_fd_solver_iterations(Some(1));
        assert_eq!(sim.fd_solver_iterations(), Some(1));
        let mut fork = sim.fork();
        assert_eq!(
            fork.fd_solver_iterations(),
            Some(1),
            "forks keep the FD solver"
        );
        let (a_one, b_one) = jacobians(&mut fork, &ctrl, &qacc);
        let (da, db) = (max_diff(&a_one, &a_conv), max_diff(&b_one, &b_conv));
        let scale = a_conv.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        eprintln!(
            "one Newton iteration vs converged: |ΔA| {da:.2e} (max |A| {scale:.2e}), |ΔB| {db:.2e}"
        );
        assert!(da < 1e-3 * scale && db < 1e-3, "|ΔA| {da}, |ΔB| {db}");
        let (a_cold, _) = jacobians(&mut fork, &ctrl, &vec![0.0; nv]);
        assert!(
            max_diff(&a_cold, &a_conv) > 10.0 * da.max(1e-9),
            "one iteration from a cold start should not converge"
        );
        fork.set_fd_solver_iterations(None);
        assert_eq!(fork.fd_solver_iterations(), None);
        let (a_back, _) = jacobians(&mut fork, &ctrl, &qacc);
        assert_eq!(a_back, a_conv, "None restores the model's own solver");
    }

    /// The closed-form B of filter actuators is the finite-difference B, and A's activation
    /// rows are `(1 − g)` on the diagonal and zero elsewhere (what the structured backward
    /// pass relies on); a motor-driven model has no closed form.
    #[test]
    fn closed_form_control_jacobian_matches_finite_differences() {
        let (mut sim, ctrl) = humanoid_in_contact();
        let (_, nv, nu, na) = sim.dims();
        let nx = 2 * nv + na;
        let rows = sim
            .control_jacobian()
            .expect("SimpleHumanoid has filter actuators");
        assert_eq!(rows.len(), nu);
        let (a, b) = jacobians(&mut sim, &ctrl, &vec![0.0; nv]);
        let mut b_closed = vec![0.0; nx * nu];
        for (j, &(r, g)) in rows.iter().enumerate() {
            assert!(
                (g - sim.timestep() / 0.03).abs() < 1e-12,
                "dt/θ with θ = 0.03: {g}"
            );
            b_closed[r * nu + j] = g;
            for c in 0..nx {
                let want = if c == r { 1.0 - g } else { 0.0 };
                let got = a[r * nx + c];
                assert!(
                    (got - want).abs() < 1e-6,
                    "A[{r}, {c}] = {got}, want {want}"
                );
            }
        }
        let d = max_diff(&b, &b_closed);
        eprintln!("closed-form vs finite-difference B: {d:.2e}");
        assert!(d < 1e-6, "|ΔB| {d}");
        let motor = Sim::from_xml_string(
            "<mujoco><worldbody><body><joint name='h' type='hinge'/><geom size='.1' fromto='0 0 0 0 0 1' type='capsule'/></body></worldbody>\
             <actuator><motor joint='h'/></actuator></mujoco>",
        )
        .unwrap();
        assert!(motor.control_jacobian().is_none());
    }

    #[test]
    fn malformed_mjcf_is_a_typed_error_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("embodied-sim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("bad.xml");
        std::fs::write(
            &p,
            "<mujoco><worldbody><body><geom type='nosuchtype'/></body></worldbody></mujoco>",
        )
        .unwrap();
        let err = Sim::from_xml(&p).err().expect("must fail");
        let msg = err.to_string();
        assert!(matches!(err, SimError::Load { .. }), "{msg}");
        assert!(msg.contains("bad.xml"), "{msg}");
        let err = Sim::from_xml(dir.join("missing.xml"))
            .err()
            .expect("must fail");
        assert!(matches!(err, SimError::Unreadable { .. }));
    }

    /// A model with a NaN, an infinity or a reversed range where the code relies on it is
    /// refused naming the element, its name and the attribute (MuJoCo compiles the NaN and inf
    /// ones with warnings only; a reversed range it refuses itself, and its message names
    /// the element); the unmutated model loads.
    #[test]
    fn models_with_bad_numbers_are_refused_naming_element_and_attribute() {
        let model = |joint: &str, actuator: &str, option: &str| {
            format!(
                "<mujoco><compiler angle='radian'/><option {option}/><worldbody><body name='arm'><joint name='elbow' type='hinge' {joint}/>\
                 <geom size='.1' mass='1'/></body></worldbody><actuator><general name='motor' joint='elbow' \
                 {actuator}/></actuator></mujoco>"
            )
        };
        let ok = "gainprm='5' biasprm='0 -5 0' ctrllimited='true' ctrlrange='-1 1'";
        Sim::from_xml_string(&model("range='-1 1'", ok, "")).expect("the clean model loads");
        let cases = [
            (
                model("", "gainprm='5' biasprm='NaN -5 0'", ""),
                "actuator 'motor' has biasprm = NaN -5 0",
            ),
            (
                model("", "gainprm='inf'", ""),
                "actuator 'motor' has gainprm = inf",
            ),
            (
                model("", "gainprm='5' dynprm='nan'", ""),
                "actuator 'motor' has dynprm = NaN",
            ),
            (
                model("limited='true' range='nan 1'", ok, ""),
                "joint 'elbow' has range = NaN 1",
            ),
            (
                model("limited='true' range='-inf 1'", ok, ""),
                "joint 'elbow' has range = -inf 1",
            ),
            (
                model("damping='nan'", ok, ""),
                "joint 'elbow' has damping = NaN",
            ),
            (
                model("", ok, "timestep='nan'"),
                "option 'option' has timestep = NaN",
            ),
        ];
        for (xml, says) in cases {
            let err = Sim::from_xml_string(&xml)
                .err()
                .unwrap_or_else(|| panic!("{says}: loaded"));
            let msg = err.to_string();
            assert!(matches!(err, SimError::BadNumber { .. }), "{msg}");
            assert!(msg.contains(says), "{msg}");
        }
        // reversed ranges: refused, by MuJoCo or by the check, naming the actuator or joint
        for (xml, names) in [
            (
                model("", "gainprm='5' ctrllimited='true' ctrlrange='1 -1'", ""),
                "motor",
            ),
            (
                model("", "gainprm='5' forcelimited='true' forcerange='1 -1'", ""),
                "motor",
            ),
            (model("limited='true' range='1 -1'", ok, ""), "elbow"),
        ] {
            let err = Sim::from_xml_string(&xml)
                .err()
                .expect("a reversed range loaded");
            let msg = err.to_string();
            assert!(msg.contains(names) && msg.contains("range"), "{msg}");
        }
    }

    /// A NaN position is reported as MuJoCo's BADQPOS warning, by name (the warning indices
    /// come from MuJoCo's enum).
    #[test]
    fn a_bad_position_is_an_unstable_error_naming_badqpos() {
        let mut sim = Sim::from_xml_string(
            "<mujoco><worldbody><body><joint type='hinge'/><geom size='.1'/></body></worldbody></mujoco>",
        )
        .unwrap();
        sim.reset();
        sim.data_mut().qpos_mut()[0] = f64::NAN;
        let err = sim.step(&[], 1).expect_err("NaN qpos");
        assert!(
            matches!(
                err,
                SimError::Unstable {
                    warning: "mjWARN_BADQPOS",
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn state_round_trips_and_fork_is_independent() {
        let mut sim = Sim::from_xml_string(
            "<mujoco><worldbody><body><joint name='h' type='hinge'/><geom size='.1' fromto='0 0 0 0 0 1' type='capsule'/></body></worldbody>\
             <actuator><motor joint='h'/></actuator></mujoco>",
        )
        .unwrap();
        sim.reset();
        sim.step(&[1.0], 10).unwrap();
        let s = sim.state();
        let mut other = sim.fork();
        other.step(&[1.0], 5).unwrap();
        sim.step(&[1.0], 5).unwrap();
        assert_eq!(
            sim.state(),
            other.state(),
            "same state + same controls = same result"
        );
        sim.set_state(&s);
        assert_eq!(sim.state(), s);
    }

    /// One model shared by threads, one data per thread: the parallel-rollout pattern.
    #[test]
    fn parallel_rollouts_on_one_model_match_sequential_ones() {
        let sim = Sim::from_xml(crate::assets::path("cartpole.xml")).unwrap();
        let rollout = |mut s: Sim, u: f64| -> Vec<f64> {
            s.set_state(&[0.0, 0.0, 3.0, 0.0, 0.0]);
            for _ in 0..200 {
                s.step(&[u], 1).unwrap();
            }
            s.state()
        };
        let seq: Vec<Vec<f64>> = [-1.0, 0.5]
            .iter()
            .map(|&u| rollout(sim.fork(), u))
            .collect();
        let par: Vec<Vec<f64>> = std::thread::scope(|sc| {
            let hs: Vec<_> = [-1.0, 0.5]
                .iter()
                .map(|&u| {
                    let s = sim.fork();
                    sc.spawn(move || rollout(s, u))
                })
                .collect();
            hs.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert_eq!(seq, par);
        assert_ne!(seq[0], seq[1]);
    }

    /// The lowest point of each geom type against a hand computation: a sphere, a capsule
    /// turned 60° from vertical, a cylinder and a box each turned 45° about x, an ellipsoid
    /// turned 90° (its y half-axis pointing down), a mesh by its lowest vertex; the floor plane
    /// and a non-colliding geom do not count.
    #[test]
    fn lowest_point_of_each_geom_type() {
        let (s45, c45) = (0.5f64.sqrt(), 0.5f64.sqrt());
        let cases = [
            ("<geom type='sphere' size='.1'/>", 1.0 - 0.1),
            ("<geom type='capsule' size='.05 .2' euler='60 0 0'/>", 1.0 - 0.2 * 0.5 - 0.05),
            (
                "<geom type='cylinder' size='.05 .2' euler='45 0 0'/>",
                1.0 - 0.2 * c45 - 0.05 * s45,
            ),
            (
                "<geom type='box' size='.1 .2 .3' euler='45 0 0'/>",
                1.0 - 0.2 * s45 - 0.3 * c45,
            ),
            ("<geom type='ellipsoid' size='.1 .2 .3' euler='90 0 0'/>", 1.0 - 0.2),
            (
                "<geom type='mesh' mesh='tet'/><geom type='sphere' size='.5' contype='0' conaffinity='0'/>",
                1.0 - 0.25,
            ),
        ];
        for (geom, want) in cases {
            let xml = format!(
                "<mujoco><asset><mesh name='tet' vertex='0 0 -.25  .3 0 .1  0 .3 .1  -.2 -.2 .1'/></asset>\
                 <worldbody><geom type='plane' size='5 5 .1' pos='0 0 -3'/>\
                 <body pos='0 0 1'><freejoint/>{geom}</body></worldbody></mujoco>"
            );
            let mut sim = Sim::from_xml_string(&xml).unwrap();
            sim.kinematics();
            let got = sim.lowest_point().unwrap();
            // mesh vertices are f32
            assert!((got - want).abs() < 1e-6, "{geom}: {got} vs {want}");
        }
        let bare = "<mujoco><worldbody><geom type='plane' size='5 5 .1'/></worldbody></mujoco>";
        assert_eq!(Sim::from_xml_string(bare).unwrap().lowest_point(), None);
    }
}
