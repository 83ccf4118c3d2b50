//! An environment conformance check in the spirit of Stable-Baselines3's `check_env`.
use rand::{rngs::StdRng, SeedableRng};

use crate::{Env, EnvError, Space};

/// Runs `episodes` random-action episodes (capped at `max_steps` steps each) and checks that:
/// observations lie in the observation space after `reset` and every `step`; rewards are
/// finite; `terminated` and `truncated` are never both set; the episode is truncated exactly
/// at `max_episode_steps` when it does not terminate; the same seed gives the same
/// trajectory; an action outside the action space is rejected with
/// [`EnvError::InvalidAction`]; and stepping after the end asks for a reset.
///
/// Returns a description of the first violation.
pub fn check_env(env: &mut dyn Env, episodes: usize, max_steps: usize) -> Result<(), String> {
    let obs_space = env.observation_space().clone();
    let act_space = env.action_space().clone();
    let id = env.id().to_string();
    let fail = |what: String| Err(format!("{id}: {what}"));

    let trajectory = |env: &mut dyn Env, seed: u64| -> Result<Vec<(Vec<f32>, f64)>, String> {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut out = vec![(env.reset(Some(seed)).map_err(|e| e.to_string())?, 0.0)];
        for _ in 0..50 {
            let s = env
                .step(&act_space.sample(&mut rng))
                .map_err(|e| e.to_string())?;
            let end = s.terminated || s.truncated;
            out.push((s.obs, s.reward));
            if end {
                break;
            }
        }
        Ok(out)
    };
    if trajectory(env, 11)? != trajectory(env, 11)? {
        return fail("the same seed gave two different trajectories".into());
    }

    let mut rng = StdRng::seed_from_u64(0);
    for ep in 0..episodes {
        let obs = env
            .reset(Some(ep as u64))
            .map_err(|e| format!("{id}: reset failed: {e}"))?;
        if !obs_space.contains(&obs) {
            return fail(format!("reset observation {obs:?} not in {obs_space}"));
        }
        let mut ended = false;
        for t in 1..=max_steps.min(env.max_episode_steps()) {
            let a = act_space.sample(&mut rng);
            if !act_space.contains(&a) {
                return fail(format!("sampled action {a:?} not in {act_space}"));
            }
            let s = env
                .step(&a)
                .map_err(|e| format!("{id}: step {t} failed: {e}"))?;
            if !obs_space.contains(&s.obs) {
                return fail(format!(
                    "step {t}: observation {:?} not in {obs_space}",
                    s.obs
                ));
            }
            if !s.reward.is_finite() {
                return fail(format!("step {t}: reward {} is not finite", s.reward));
            }
            if s.terminated && s.truncated {
                return fail(format!("step {t}: terminated and truncated both set"));
            }
            if s.truncated && t != env.max_episode_steps() {
                return fail(format!(
                    "step {t}: truncated before the limit {}",
                    env.max_episode_steps()
                ));
            }
            if !s.terminated && !s.truncated && t == env.max_episode_steps() {
                return fail(format!(
                    "step {t}: the time limit passed without truncation"
                ));
            }
            if s.terminated || s.truncated {
                ended = true;
                break;
            }
        }
        if ended
            && !matches!(
                env.step(&act_space.sample(&mut rng)),
                Err(EnvError::NeedsReset(_))
            )
        {
            return fail("step after the episode ended did not ask for a reset".into());
        }
    }

    env.reset(Some(0)).map_err(|e| e.to_string())?;
    let bad = match &act_space {
        Space::Box(b) => b
            .high
            .iter()
            .map(|h| if h.is_finite() { h + 1.0 } else { f32::NAN })
            .collect(),
        Space::Discrete(d) => vec![d.n as f32],
    };
    if !matches!(env.step(&bad), Err(EnvError::InvalidAction { .. })) {
        return fail(format!(
            "action {bad:?} outside {act_space} was not rejected"
        ));
    }
    if !matches!(
        env.step(&vec![0.0; act_space.dim() + 1]),
        Err(EnvError::InvalidAction { .. })
    ) {
        return fail("an action of the wrong length was not rejected".into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Cartpole, CartpoleConfig, MountainCarContinuous};

    #[test]
    fn every_env_passes_the_checker() {
        check_env(&mut MountainCarContinuous::new(), 3, 1000).unwrap();
        check_env(
            &mut Cartpole::new(CartpoleConfig::default()).unwrap(),
            2,
            1000,
        )
        .unwrap();
        let noisy = CartpoleConfig {
            init_noise: 0.01,
            max_episode_steps: 200,
            ..Default::default()
        };
        check_env(&mut Cartpole::new(noisy).unwrap(), 2, 1000).unwrap();
    }

    /// A broken env the checker must catch: it truncates one step early.
    #[test]
    fn checker_catches_an_early_truncation() {
        struct Early(MountainCarContinuous, usize);
        impl Env for Early {
            fn id(&self) -> &str {
                "early"
            }
            fn spec(&self) -> &crate::EnvSpec {
                self.0.spec()
            }
            fn max_episode_steps(&self) -> usize {
                20
            }
            fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
                self.1 = 0;
                self.0.reset(seed)
            }
            fn step(&mut self, a: &[f32]) -> Result<crate::Step, EnvError> {
                self.1 += 1;
                let mut s = self.0.step(a)?;
                s.truncated = self.1 >= 19;
                Ok(s)
            }
        }
        let err = check_env(&mut Early(MountainCarContinuous::new(), 0), 1, 100).unwrap_err();
        assert!(err.contains("truncated before the limit"), "{err}");
    }
}
