//! Motion tracking, thesis eq. 5.3:
//! `c = ws·Σ_j nL2_{αs_j}(m_j − m̂_j) + wu·nL2_{αu}(u) + wa·nL2_{αa}(ȧ)`.
//!
//! Residual layout: one 3-vector per tracked site (model site minus reference marker), then
//! the controls `u` (`nu`), then the activation rates `ȧ` (`na`; absent when the model has no
//! activations). The thesis writes the site error as `|m − m̂|` element-wise; the norm is the
//! same either way, and the signed difference keeps the residual smooth.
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
    pub fn new(sim: &Sim, motion: Motion, site_map: &[(String, String)], w: &TrackingWeights) -> Result<Self, SimError> {
        let (_, nv, nu, na) = sim.dims();
        let mut sites = Vec::new();
        let mut terms = Vec::new();
        for (marker, site) in site_map {
            let col = motion.sites.iter().position(|s| s == marker).ok_or_else(|| SimError::MissingName {
                model: format!("motion {}", motion.name),
                kind: "marker",
                name: marker.clone(),
            })?;
            sites.push((sim.id(MjtObjBase::mjOBJ_SITE, site)?, col));
            terms.push(Term { name: format!("site_{marker}"), dim: 3, weight: w.sites, norm: Norm::SmoothL2 { alpha: w.alpha_sites } });
        }
        terms.push(Term { name: "ctrl".into(), dim: nu, weight: w.ctrl, norm: Norm::SmoothL2 { alpha: w.alpha_ctrl } });
        let m = sim.model().ffi();
        let mut acts = Vec::new();
        for i in 0..nu {
            // SAFETY: the model arrays have nu entries (dyntype) and nu*mjNDYN (dynprm).
            let (dyntype, tau) = unsafe { (*m.actuator_dyntype.add(i), *m.actuator_dynprm.add(i * 10)) };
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
            terms.push(Term { name: "act_dot".into(), dim: na, weight: w.act_dot, norm: Norm::SmoothL2 { alpha: w.alpha_act_dot } });
        }
        Ok(Self { motion, sites, terms, acts, nv, nu })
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
                jx[(3 * k + i) * nx..(3 * k + i) * nx + nv].copy_from_slice(&jacp[i * nv..(i + 1) * nv]);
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
