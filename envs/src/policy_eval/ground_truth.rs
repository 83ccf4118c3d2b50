//! Monte Carlo ground truth (A.2.2): from each evaluation state, `rollouts` episodes of at most
//! `horizon` steps, the discounted returns averaged.
//!
//! Deterministic regardless of thread scheduling: state `i` draws from its own RNG seeded by
//! `(seed, i)`, and threads only split the list of states.
use rand::{rngs::StdRng, SeedableRng};

/// `n × n` evenly spaced points of `[lo0, hi0] × [lo1, hi1]`, row-major over the first
/// coordinate (both ends included).
pub fn grid_states(n: usize, lo: [f64; 2], hi: [f64; 2]) -> Vec<[f64; 2]> {
    let at = |k: usize, d: usize| {
        if n == 1 {
            0.5 * (lo[d] + hi[d])
        } else {
            lo[d] + (hi[d] - lo[d]) * k as f64 / (n - 1) as f64
        }
    };
    (0..n)
        .flat_map(|i| (0..n).map(move |j| [at(i, 0), at(j, 1)]))
        .collect()
}

/// The RNG of evaluation state `i`: a function of `(seed, i)` only.
pub fn state_rng(seed: u64, i: usize) -> StdRng {
    StdRng::seed_from_u64(
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (i as u64).wrapping_mul(0xD1B5_4A32_D192_ED03)
            ^ 0x6d63,
    )
}

/// Discounted Monte Carlo values of `states` under a policy folded into `step`
/// (`step(state, rng) -> (next_state, reward, terminal)`, the policy's own draws included).
/// Runs on `threads` threads (at least one); `on_state` is called after each state finishes
/// (for a progress bar).
#[allow(clippy::too_many_arguments)]
pub fn monte_carlo_values<S, F>(
    states: &[S],
    rollouts: usize,
    horizon: usize,
    gamma: f64,
    seed: u64,
    threads: usize,
    step: F,
    on_state: &(dyn Fn() + Sync),
) -> Vec<f64>
where
    S: Clone + Sync,
    F: Fn(&S, &mut StdRng) -> (S, f64, bool) + Sync,
{
    let mut values = vec![0.0; states.len()];
    let threads = threads.max(1).min(states.len().max(1));
    let chunk = states.len().div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        for (c, out) in values.chunks_mut(chunk).enumerate() {
            let step = &step;
            scope.spawn(move || {
                for (k, v) in out.iter_mut().enumerate() {
                    let i = c * chunk + k;
                    let mut rng = state_rng(seed, i);
                    let mut total = 0.0;
                    for _ in 0..rollouts {
                        let (mut s, mut ret, mut disc) = (states[i].clone(), 0.0, 1.0);
                        for _ in 0..horizon {
                            let (next, r, terminal) = step(&s, &mut rng);
                            ret += disc * r;
                            disc *= gamma;
                            if terminal {
                                break;
                            }
                            s = next;
                        }
                        total += ret;
                    }
                    *v = total / rollouts as f64;
                    on_state();
                }
            });
        }
    });
    values
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn grid_covers_the_box() {
        let g = grid_states(3, [0.0, -1.0], [1.0, 1.0]);
        assert_eq!(g.len(), 9);
        assert_eq!(g[0], [0.0, -1.0]);
        assert_eq!(g[8], [1.0, 1.0]);
        assert_eq!(g[1], [0.0, 0.0]);
    }

    /// A constant reward of 1 for 10 steps has the return (1 − γ¹⁰)/(1 − γ), and the values do
    /// not depend on the number of threads.
    #[test]
    fn returns_are_discounted_and_thread_independent() {
        let states: Vec<f64> = (0..7).map(|i| i as f64).collect();
        let step = |s: &f64, rng: &mut StdRng| {
            (*s, 1.0 + 0.1 * rng.random_range(-1.0..1.0) + 0.0 * s, false)
        };
        let one = monte_carlo_values(&states, 20, 10, 0.9, 3, 1, step, &|| {});
        let two = monte_carlo_values(&states, 20, 10, 0.9, 3, 3, step, &|| {});
        assert_eq!(one, two);
        let exact = (1.0 - 0.9f64.powi(10)) / 0.1;
        assert!(
            one.iter().all(|v| (v - exact).abs() < 0.2),
            "{one:?} vs {exact}"
        );
    }
}
