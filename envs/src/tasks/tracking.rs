//! Motion tracking, thesis eq. 5.3:
//! `c = ws·Σ_j nL2_{αs_j}(m_j − m̂_j) + wu·nL2_{αu}(u) + wa·nL2_{αa}(ȧ)`.
//!
//! Residual layout: one 3-vector per tracked site (model site minus reference marker), then
//! the controls `u` (`nu`), then the activation rates `ȧ` (`na`; absent when the model has no
//! activations). The thesis writes the site error as `|m − m̂|` element-wise; the norm is the
//! same either way, and the signed difference keeps the residual smooth.
use std::collections::BTreeMap;

use mujoco_rs::prelude::*;
use serde::{Deserialize, Serialize};

use super::{Norm, Task, Term};
use crate::{Motion, Sim, SimError};

/// Weights and norm radii of the tracking cost (MJPC's humanoid tracking task is the
/// reference for the magnitudes).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingWeights {
    /// `ws`: weight of each site term.
    pub sites: f64,
    /// `αs`: smooth radius of the site norms (metres), one for all sites.
    pub alpha_sites: f64,
    /// `wu`: weight of the control term.
    pub ctrl: f64,
    /// `αu`.
    pub alpha_ctrl: f64,
    /// `wa`: weight of the activation-rate term.
    pub act_dot: f64,
    /// `αa`.
    pub alpha_act_dot: f64,
    /// Per-marker factors on `ws` (a marker not listed: 1). Not in eq. 5.3, which has one
    /// `ws`; here so a person can drop or stress one site while `track --interactive` runs.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub site_weights: BTreeMap<String, f64>,
}

impl TrackingWeights {
    /// `ws` times the marker's factor.
    pub fn site_weight(&self, marker: &str) -> f64 {
        self.sites * self.site_weights.get(marker).copied().unwrap_or(1.0)
    }
}

/// How an actuator's activation evolves, for `ȧ` and its derivatives.
#[derive(Clone, Copy, Debug, PartialEq)]
enum ActDyn {
    /// `ȧ = (u − a)/τ` (MuJoCo `filter` / `filterexact`).
    Filter { tau: f64 },
    /// `ȧ = u` (MuJoCo `integrator`).
    Integrator,
}

/// The tracking task over one reference motion.
#[derive(Clone)]
pub struct TrackingTask {
    motion: Motion,
    /// (model site id, motion column) per tracked site.
    sites: Vec<(usize, usize)>,
    terms: Vec<Term>,
    /// (actuator index, dynamics) per activation slot.
    acts: Vec<(usize, ActDyn)>,
    nv: usize,
    nu: usize,
}

impl TrackingTask {
    /// Builds the task. `site_map`: (motion marker, model site name) pairs; every marker named
    /// must be in the motion and every site in the model.
    pub fn new(
        sim: &Sim,
        motion: Motion,
        site_map: &[(String, String)],
        w: &TrackingWeights,
    ) -> Result<Self, SimError> {
        let (_, nv, nu, na) = sim.dims();
        let mut sites = Vec::new();
        let mut terms = Vec::new();
        for (marker, site) in site_map {
            let col = motion
                .sites
                .iter()
                .position(|s| s == marker)
                .ok_or_else(|| SimError::MissingName {
                    model: format!("motion {}", motion.name),
                    kind: "marker",
                    name: marker.clone(),
                })?;
            sites.push((sim.id(MjtObjBase::mjOBJ_SITE, site)?, col));
            terms.push(Term {
                name: format!("site_{marker}"),
                dim: 3,
                weight: 0.0,
                norm: Norm::Quadratic,
            });
        }
        terms.push(Term {
            name: "ctrl".into(),
            dim: nu,
            weight: 0.0,
            norm: Norm::Quadratic,
        });
        let m = sim.model().ffi();
        let mut acts = Vec::new();
        for i in 0..nu {
            // SAFETY: the model arrays have nu entries (dyntype) and nu*mjNDYN (dynprm).
            let (dyntype, tau) =
                unsafe { (*m.actuator_dyntype.add(i), *m.actuator_dynprm.add(i * 10)) };
            let d = match dyntype as u32 {
                0 => continue, // mjDYN_NONE: no activation
                1 => ActDyn::Integrator,
                2 | 3 => ActDyn::Filter { tau },
                other => {
                    return Err(SimError::Load {
                        path: "<model>".into(),
                        message: format!("actuator {i}: dyntype {other} (muscle/user) is not supported by the tracking cost's ȧ term; use filter, filterexact, integrator or none"),
                    })
                }
            };
            acts.push((i, d));
        }
        if acts.len() != na {
            return Err(SimError::Load {
                path: "<model>".into(),
                message: format!("{} actuators with activation but na = {na}", acts.len()),
            });
        }
        if na > 0 {
            terms.push(Term {
                name: "act_dot".into(),
                dim: na,
                weight: 0.0,
                norm: Norm::Quadratic,
            });
        }
        let mut task = Self {
            motion,
            sites,
            terms,
            acts,
            nv,
            nu,
        };
        task.set_weights(w);
        Ok(task)
    }

    /// Sets every term's weight and radius from `w` (the residual layout is unchanged, so a
    /// planner keeps working on the same task while a person retunes it).
    pub fn set_weights(&mut self, w: &TrackingWeights) {
        let n_sites = self.sites.len();
        for (k, t) in self.terms.iter_mut().enumerate() {
            // the site terms come first (named `site_<marker>`), then ctrl, then act_dot
            let (weight, alpha) = match (k < n_sites, t.name.as_str()) {
                (true, name) => (w.site_weight(&name["site_".len()..]), w.alpha_sites),
                (false, "ctrl") => (w.ctrl, w.alpha_ctrl),
                _ => (w.act_dot, w.alpha_act_dot),
            };
            t.weight = weight;
            t.norm = Norm::SmoothL2 { alpha };
        }
    }

    /// The reference motion.
    pub fn motion(&self) -> &Motion {
        &self.motion
    }
    /// Tracked sites: (model site id, motion column).
    pub fn sites(&self) -> &[(usize, usize)] {
        &self.sites
    }
    /// Reference marker positions of the tracked sites at time `t`.
    pub fn reference(&self, t: f64) -> Vec<[f64; 3]> {
        let all = self.motion.at(t);
        self.sites.iter().map(|&(_, c)| all[c]).collect()
    }
    /// Model positions of the tracked sites (after kinematics).
    pub fn site_positions(&self, sim: &Sim) -> Vec<[f64; 3]> {
        let xpos = sim.data().site_xpos();
        self.sites.iter().map(|&(s, _)| xpos[s]).collect()
    }
}

impl Task for TrackingTask {
    fn terms(&self) -> &[Term] {
        &self.terms
    }

    fn residual(&self, sim: &Sim, time: f64, ctrl: &[f64], r: &mut [f64]) {
        let reference = self.reference(time);
        let xpos = sim.data().site_xpos();
        for (k, ((s, _), m_hat)) in self.sites.iter().zip(&reference).enumerate() {
            for i in 0..3 {
                r[3 * k + i] = xpos[*s][i] - m_hat[i];
            }
        }
        let off = 3 * self.sites.len();
        r[off..off + self.nu].copy_from_slice(ctrl);
        let act = sim.data().act();
        for (slot, &(i, d)) in self.acts.iter().enumerate() {
            r[off + self.nu + slot] = match d {
                ActDyn::Filter { tau } => (ctrl[i] - act[slot]) / tau,
                ActDyn::Integrator => ctrl[i],
            };
        }
    }

    fn residual_jacobians(&self, sim: &Sim, _time: f64, jx: &mut [f64], ju: &mut [f64]) {
        let (nv, nu, na) = (self.nv, self.nu, self.acts.len());
        let nx = 2 * nv + na;
        jx.fill(0.0);
        ju.fill(0.0);
        for (k, &(s, _)) in self.sites.iter().enumerate() {
            let (jacp, _) = sim.data().jac_site(true, false, s);
            for i in 0..3 {
                jx[(3 * k + i) * nx..(3 * k + i) * nx + nv]
                    .copy_from_slice(&jacp[i * nv..(i + 1) * nv]);
            }
        }
        let off = 3 * self.sites.len();
        for i in 0..nu {
            ju[(off + i) * nu + i] = 1.0;
        }
        for (slot, &(i, d)) in self.acts.iter().enumerate() {
            let row = off + nu + slot;
            match d {
                ActDyn::Filter { tau } => {
                    jx[row * nx + 2 * nv + slot] = -1.0 / tau;
                    ju[row * nu + i] = 1.0 / tau;
                }
                ActDyn::Integrator => ju[row * nu + i] = 1.0,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::CMU_SITES;

    /// Two frames with every CMU marker at one point, and the SimpleHumanoid's site map.
    fn still_motion() -> (Motion, Vec<(String, String)>) {
        let motion = Motion {
            name: "m".into(),
            fps: 30.0,
            sites: CMU_SITES.iter().map(|s| s.to_string()).collect(),
            frames: vec![CMU_SITES.iter().map(|_| [0.1, -0.2, 0.9]).collect(); 2],
            qpos0: None,
            qvel0: None,
        };
        let map = CMU_SITES
            .iter()
            .map(|s| (s.to_string(), format!("tracking[{s}]")))
            .collect();
        (motion, map)
    }

    /// The analytic residual Jacobians (site Jacobians, the ȧ filter terms) match central
    /// finite differences of the residual in MuJoCo's tangent space.
    #[test]
    fn residual_jacobians_match_finite_differences() {
        let mut sim = Sim::from_xml(crate::assets::path("simple_humanoid.xml")).unwrap();
        let (nq, nv, nu, na) = sim.dims();
        let (motion, map) = still_motion();
        let w = TrackingWeights {
            sites: 1.0,
            alpha_sites: 0.1,
            ctrl: 0.1,
            alpha_ctrl: 0.3,
            act_dot: 0.01,
            alpha_act_dot: 1.0,
            site_weights: Default::default(),
        };
        let task = TrackingTask::new(&sim, motion, &map, &w).unwrap();
        let nr = task.residual_dim();
        assert_eq!(nr, 48 + nu + na);
        sim.reset();
        let mut state = sim.state();
        for (i, v) in state[1 + 7..1 + nq].iter_mut().enumerate() {
            *v = 0.1 * ((i as f64) * 0.7).sin();
        }
        for (i, v) in state[1 + nq + nv..].iter_mut().enumerate() {
            *v = 0.2 * ((i as f64) * 1.3).cos();
        }
        sim.set_state(&state);
        let ctrl: Vec<f64> = (0..nu).map(|i| 0.3 * ((i as f64) * 0.4).sin()).collect();
        let nx = 2 * nv + na;
        let (mut jx, mut ju) = (vec![0.0; nr * nx], vec![0.0; nr * nu]);
        sim.kinematics();
        task.residual_jacobians(&sim, 0.0, &mut jx, &mut ju);
        let residual_at = |sim: &mut Sim, s: &[f64], u: &[f64]| {
            sim.load_state(s);
            sim.kinematics();
            let mut r = vec![0.0; nr];
            task.residual(sim, 0.0, u, &mut r);
            r
        };
        let eps = 1e-6;
        // central differences of the residual against one column of an analytic Jacobian
        let agree = |rp: &[f64], rm: &[f64], analytic: &dyn Fn(usize) -> f64, of: String| {
            for i in 0..nr {
                let fd = (rp[i] - rm[i]) / (2.0 * eps);
                let a = analytic(i);
                assert!(
                    (fd - a).abs() < 1e-5 * (1.0 + fd.abs()),
                    "d r[{i}] / d {of}: fd {fd} vs {a}"
                );
            }
        };
        let model = sim.model().clone();
        for c in 0..nx {
            let (mut sp, mut sm) = (state.clone(), state.clone());
            if c < nv {
                let mut dq = vec![0.0; nv];
                dq[c] = 1.0;
                model.integrate_pos(&mut sp[1..1 + nq], &dq, eps);
                model.integrate_pos(&mut sm[1..1 + nq], &dq, -eps);
            } else if c < 2 * nv {
                sp[1 + nq + c - nv] += eps;
                sm[1 + nq + c - nv] -= eps;
            } else {
                sp[1 + nq + nv + c - 2 * nv] += eps;
                sm[1 + nq + nv + c - 2 * nv] -= eps;
            }
            let (rp, rm) = (
                residual_at(&mut sim, &sp, &ctrl),
                residual_at(&mut sim, &sm, &ctrl),
            );
            agree(&rp, &rm, &|i| jx[i * nx + c], format!("x[{c}]"));
        }
        for c in 0..nu {
            let (mut up, mut um) = (ctrl.clone(), ctrl.clone());
            up[c] += eps;
            um[c] -= eps;
            let (rp, rm) = (
                residual_at(&mut sim, &state, &up),
                residual_at(&mut sim, &state, &um),
            );
            agree(&rp, &rm, &|i| ju[i * nu + c], format!("u[{c}]"));
        }
    }

    /// A marker's factor scales only its own term, and `set_weights` on a built task gives
    /// the same costs as building it with those weights.
    #[test]
    fn site_weights_scale_one_term_and_set_weights_equals_a_fresh_task() {
        let sim = Sim::from_xml(crate::assets::path("simple_humanoid.xml")).unwrap();
        let (_, _, nu, na) = sim.dims();
        let (motion, map) = still_motion();
        let mut w = TrackingWeights {
            sites: 2.0,
            alpha_sites: 0.05,
            ctrl: 0.1,
            alpha_ctrl: 0.3,
            act_dot: 0.01,
            alpha_act_dot: 1.0,
            site_weights: Default::default(),
        };
        let r: Vec<f64> = (0..48 + nu + na).map(|i| 0.01 * i as f64).collect();
        let mut task = TrackingTask::new(&sim, motion.clone(), &map, &w).unwrap();
        let before = task.term_costs(&r);
        let head = CMU_SITES.iter().position(|s| *s == "head").unwrap();
        w.site_weights.insert("head".into(), 0.0);
        w.site_weights.insert("lhand".into(), 3.0);
        task.set_weights(&w);
        let after = task.term_costs(&r);
        let lhand = CMU_SITES.iter().position(|s| *s == "lhand").unwrap();
        for (i, (a, b)) in after.iter().zip(&before).enumerate() {
            let want = match i {
                _ if i == head => 0.0,
                _ if i == lhand => 3.0 * b,
                _ => *b,
            };
            assert!(
                (a - want).abs() <= 1e-12 * b.abs(),
                "term {i}: {a} vs {want}"
            );
        }
        assert!(before[head] > 0.0);
        let fresh = TrackingTask::new(&sim, motion, &map, &w).unwrap();
        assert_eq!(fresh.term_costs(&r), after);
    }
}
