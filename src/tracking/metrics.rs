//! Tracking metrics (thesis section 5.5.1): MPJPE-g `= mean_{t,j} ‖m − m̂‖`, MPJPE-l the same
//! after subtracting the pelvis from both (over the other sites; `mpjpe_l_phc` as PHC computes
//! it, the root's zero error counted in the mean), and the failure criteria `T^mean_τ` (eq. 5.4: the
//! mean site error exceeds τ at some step) and `T^max_τ` (eq. 5.5: any site error exceeds τ).
use serde::Serialize;

/// Running per-clip error statistics.
#[derive(Clone, Debug, Default)]
pub struct TrackingErrors {
    /// Index of the root (pelvis) site among the tracked sites.
    pub root: usize,
    sum_g: f64,
    sum_l: f64,
    n_g: usize,
    n_l: usize,
    /// Per step: mean site error (for `T^mean`).
    pub step_mean: Vec<f64>,
    /// Per step: largest site error (for `T^max`).
    pub step_max: Vec<f64>,
    /// The step at which the simulation became unstable, if it did (a failure under every
    /// criterion from there on).
    pub unstable_at: Option<usize>,
}

/// The per-clip numbers of `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct ClipSummary {
    /// Clip name.
    pub clip: String,
    /// Control steps tracked.
    pub frames: usize,
    /// MPJPE-g (metres).
    pub mpjpe_g: f64,
    /// MPJPE-l (metres): root-relative, the root excluded.
    pub mpjpe_l: f64,
    /// MPJPE-l as PHC computes it (metres): root-relative, the root's zero error included
    /// in the mean, so `mpjpe_l · (J − 1) / J` for J sites.
    pub mpjpe_l_phc: f64,
    /// Success under `T^max_0.5` (no site ever more than 0.5 m off).
    pub success_max_0_5: bool,
    /// Success under `T^mean_0.5`.
    pub success_mean_0_5: bool,
    /// First step failing `T^max_0.5`, if any.
    pub fail_step_max_0_5: Option<usize>,
    /// First step failing `T^mean_0.5`, if any.
    pub fail_step_mean_0_5: Option<usize>,
    /// Worst mean site error over the clip (success under `T^mean_τ` iff ≤ τ).
    pub worst_mean_error: f64,
    /// Worst single site error over the clip (success under `T^max_τ` iff ≤ τ); infinite
    /// (`null`) when the simulation became unstable.
    pub worst_max_error: f64,
    /// Control step at which the simulation became unstable (tracking ended there).
    pub unstable_at_step: Option<usize>,
    /// Simulated seconds per wall second.
    pub realtime_factor: f64,
    /// Planner name.
    pub planner: String,
}

impl TrackingErrors {
    /// Statistics with `root` as the pelvis site index.
    pub fn new(root: usize) -> Self {
        Self {
            root,
            ..Default::default()
        }
    }

    /// Adds one step: model sites `m` and reference sites `m_hat` (same order). Returns the
    /// per-site global errors.
    pub fn push(&mut self, m: &[[f64; 3]], m_hat: &[[f64; 3]]) -> Vec<f64> {
        let d = |a: [f64; 3], b: [f64; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        let errs: Vec<f64> = m.iter().zip(m_hat).map(|(a, b)| d(*a, *b)).collect();
        let (r, rh) = (m[self.root], m_hat[self.root]);
        for (j, (a, b)) in m.iter().zip(m_hat).enumerate() {
            self.sum_g += errs[j];
            self.n_g += 1;
            if j != self.root {
                let la = [a[0] - r[0], a[1] - r[1], a[2] - r[2]];
                let lb = [b[0] - rh[0], b[1] - rh[1], b[2] - rh[2]];
                self.sum_l += d(la, lb);
                self.n_l += 1;
            }
        }
        self.step_mean
            .push(errs.iter().sum::<f64>() / errs.len() as f64);
        self.step_max.push(errs.iter().copied().fold(0.0, f64::max));
        errs
    }

    /// MPJPE-g.
    pub fn mpjpe_g(&self) -> f64 {
        self.sum_g / self.n_g.max(1) as f64
    }
    /// MPJPE-l (root-relative, the root itself excluded).
    pub fn mpjpe_l(&self) -> f64 {
        self.sum_l / self.n_l.max(1) as f64
    }
    /// MPJPE-l as PHC: root-relative over all sites, the root contributing its zero.
    pub fn mpjpe_l_phc(&self) -> f64 {
        self.sum_l / (self.n_l + self.step_mean.len()).max(1) as f64
    }
    /// Records that the simulation became unstable at the next step: tracking ends, and the
    /// clip fails every criterion from that step.
    pub fn simulation_failed(&mut self) {
        self.unstable_at.get_or_insert(self.step_mean.len());
    }
    /// First step at which `T^max_τ` fails.
    pub fn fail_step_max(&self, tau: f64) -> Option<usize> {
        self.first_failure(&self.step_max, tau)
    }
    /// First step at which `T^mean_τ` fails.
    pub fn fail_step_mean(&self, tau: f64) -> Option<usize> {
        self.first_failure(&self.step_mean, tau)
    }
    fn first_failure(&self, errors: &[f64], tau: f64) -> Option<usize> {
        errors.iter().position(|e| *e > tau).or(self.unstable_at)
    }
    fn worst(&self, errors: &[f64]) -> f64 {
        match self.unstable_at {
            Some(_) => f64::INFINITY,
            None => errors.iter().copied().fold(0.0, f64::max),
        }
    }

    /// The clip's summary.
    pub fn summary(&self, clip: &str, realtime_factor: f64, planner: &str) -> ClipSummary {
        ClipSummary {
            clip: clip.into(),
            frames: self.step_mean.len(),
            mpjpe_g: self.mpjpe_g(),
            mpjpe_l: self.mpjpe_l(),
            mpjpe_l_phc: self.mpjpe_l_phc(),
            success_max_0_5: self.fail_step_max(0.5).is_none(),
            success_mean_0_5: self.fail_step_mean(0.5).is_none(),
            fail_step_max_0_5: self.fail_step_max(0.5),
            fail_step_mean_0_5: self.fail_step_mean(0.5),
            worst_mean_error: self.worst(&self.step_mean),
            worst_max_error: self.worst(&self.step_max),
            unstable_at_step: self.unstable_at,
            realtime_factor,
            planner: planner.into(),
        }
    }
}

/// Success rate versus τ (figure 5.5): for each τ, the fraction of clips whose worst error
/// (mean or max criterion) stays ≤ τ.
pub fn success_curve(worst: &[f64], taus: &[f64]) -> Vec<f64> {
    taus.iter()
        .map(|t| worst.iter().filter(|w| **w <= *t).count() as f64 / worst.len().max(1) as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-computed case: two sites, two steps.
    #[test]
    fn mpjpe_and_failures_match_hand_computation() {
        let mut e = TrackingErrors::new(0);
        // step 0: root exact, site 1 off by 0.3 along x -> global errors [0, 0.3], local [0.3]
        e.push(
            &[[0.0, 0.0, 1.0], [0.3, 0.0, 1.0]],
            &[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]],
        );
        // step 1: everything shifted by 0.6 in z -> global [0.6, 0.6], local [0]
        e.push(
            &[[0.0, 0.0, 1.6], [0.0, 0.0, 1.6]],
            &[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]],
        );
        assert!((e.mpjpe_g() - 1.5 / 4.0).abs() < 1e-12);
        assert!((e.mpjpe_l() - 0.15).abs() < 1e-12);
        // PHC's: local errors [0, 0.3] and [0, 0] over four entries
        assert!((e.mpjpe_l_phc() - 0.3 / 4.0).abs() < 1e-12);
        assert_eq!(e.fail_step_max(0.5), Some(1));
        assert_eq!(e.fail_step_mean(0.5), Some(1));
        assert_eq!(e.fail_step_mean(0.7), None);
        assert!((e.step_mean[0] - 0.15).abs() < 1e-12 && (e.step_mean[1] - 0.6).abs() < 1e-12);
        let s = e.summary("x", 1.0, "ilqg");
        assert!(!s.success_max_0_5 && (s.worst_max_error - 0.6).abs() < 1e-12);
        assert_eq!(
            success_curve(&[0.2, 0.6], &[0.1, 0.5, 1.0]),
            vec![0.0, 0.5, 1.0]
        );
    }

    /// A simulation that became unstable fails every criterion from that step, however
    /// small the errors before it were (it used to report success on zero frames).
    #[test]
    fn an_unstable_simulation_is_a_failure() {
        let mut e = TrackingErrors::new(0);
        let at = [[0.0, 0.0, 1.0], [0.1, 0.0, 1.0]];
        e.push(&at, &at);
        e.simulation_failed();
        let s = e.summary("clip", 1.0, "ilqg");
        assert_eq!((s.frames, s.unstable_at_step), (1, Some(1)));
        assert!(!s.success_max_0_5 && !s.success_mean_0_5);
        assert_eq!(
            (s.fail_step_max_0_5, s.fail_step_mean_0_5),
            (Some(1), Some(1))
        );
        assert!(s.worst_max_error.is_infinite());
        assert_eq!(
            success_curve(&[s.worst_max_error], &[0.5, 1e9]),
            vec![0.0, 0.0]
        );
        let mut none = TrackingErrors::new(0);
        none.simulation_failed();
        assert!(!none.summary("clip", 0.0, "sampling").success_max_0_5);
    }
}
