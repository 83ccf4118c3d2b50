//! Retrace targets (thesis eq. B.8–B.9; Munos et al. 2016) over whole episodes, in their
//! recursive form: with traces `c_t = λ·min(1, π(a_t|x_t)/b(a_t|x_t))` (the importance
//! weights clipped to [0, 1], λ-returns rather than n-step),
//!
//! ```text
//! Q_ret(t) = r_t + γ [ V'(x_{t+1}) + c_{t+1} (Q_ret(t+1) − Q'(x_{t+1}, a_{t+1})) ]
//! ```
//!
//! which unrolls to B.8's `Q'(x_t, a_t) + Σ_{j≥t} γ^{j−t} (Π_{i=t+1..j} c_i) δ_j` with
//! `δ_j = r_j + γ V'(x_{j+1}) − Q'(x_j, a_j)` and `V'(x) = E_{z~πH, a~πL}[Q'(x, a)]`. The
//! episode's last step bootstraps `V'` when the time limit cut it and not when it terminated.

/// One batch of episodes, `[B, T]` row-major, steps past an episode's length ignored.
pub struct RetraceInputs<'a> {
    /// Rewards.
    pub reward: &'a [f32],
    /// `Q'(x_t, a_t)`, the target critics' (double-Q min) value of the taken action.
    pub q_taken: &'a [f32],
    /// `V'(x_{t+1})`, the target value of the successor under the current policy.
    pub v_next: &'a [f32],
    /// `log π(a_t|x_t) − log b(a_t|x_t)`.
    pub log_ratio: &'a [f32],
    /// Episode lengths.
    pub lens: &'a [usize],
    /// Whether each episode terminated.
    pub terminated: &'a [bool],
    /// Steps per row.
    pub t: usize,
}

/// The Retrace targets `Q_ret(t)` `[B, T]` (0 on padding).
pub fn retrace_targets(x: &RetraceInputs, gamma: f32, lambda: f32) -> Vec<f32> {
    let t_max = x.t;
    let mut out = vec![0.0; x.lens.len() * t_max];
    for (b, (&len, &terminated)) in x.lens.iter().zip(x.terminated).enumerate() {
        let row = b * t_max;
        for t in (0..len).rev() {
            let i = row + t;
            let tail = if t + 1 == len {
                if terminated {
                    0.0
                } else {
                    x.v_next[i]
                }
            } else {
                let c = lambda * x.log_ratio[i + 1].exp().min(1.0);
                x.v_next[i] + c * (out[i + 1] - x.q_taken[i + 1])
            };
            out[i] = x.reward[i] + gamma * tail;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-made 3-step episode, γ = 0.9, λ = 0.5, ratios π/b = (2, 0.5, 3): c_1 = 0.25,
    /// c_2 = 0.5 (clipped from 1.5). Terminated: Q_ret(2) = 2,
    /// Q_ret(1) = 0 + 0.9 (1.2 + 0.5 (2 − 1.5)) = 1.305,
    /// Q_ret(0) = 1 + 0.9 (0.8 + 0.25 (1.305 − 1)) = 1.788625; the same from B.8's sum,
    /// 0.5 + δ0 + 0.9·0.25·δ1 + 0.81·0.25·0.5·δ2 with δ = (1.22, 0.08, 0.5). Truncated
    /// instead, the last step bootstraps: Q_ret(2) = 2 + 0.9·9 = 10.1.
    #[test]
    fn retrace_targets_match_a_hand_computation() {
        let ratio: Vec<f32> = [2.0f32, 0.5, 3.0].iter().map(|r| r.ln()).collect();
        let mk = |terminated: bool| {
            let t = [terminated];
            retrace_targets(
                &RetraceInputs {
                    reward: &[1.0, 0.0, 2.0, 0.0],
                    q_taken: &[0.5, 1.0, 1.5, 0.0],
                    v_next: &[0.8, 1.2, 9.0, 0.0],
                    log_ratio: &[ratio[0], ratio[1], ratio[2], 0.0],
                    lens: &[3],
                    terminated: &t,
                    t: 4,
                },
                0.9,
                0.5,
            )
        };
        let y = mk(true);
        let close = |a: f32, b: f32| (a - b).abs() < 1e-5;
        assert!(
            close(y[2], 2.0) && close(y[1], 1.305) && close(y[0], 1.788625),
            "{y:?}"
        );
        assert_eq!(y[3], 0.0, "padding");
        let sum_form = 0.5 + 1.22 + 0.9 * 0.25 * 0.08 + 0.81 * 0.25 * 0.5 * 0.5;
        assert!(close(y[0], sum_form));
        let y = mk(false);
        assert!(close(y[2], 10.1), "{y:?}");
        assert!(close(y[1], 0.9 * (1.2 + 0.5 * (10.1 - 1.5))), "{y:?}");
    }

    /// With every trace cut (π/b → 0) Retrace is the one-step expected-SARSA target.
    #[test]
    fn zero_traces_give_one_step_targets() {
        let y = retrace_targets(
            &RetraceInputs {
                reward: &[1.0, 2.0],
                q_taken: &[5.0, 7.0],
                v_next: &[3.0, 4.0],
                log_ratio: &[-100.0, -100.0],
                lens: &[2],
                terminated: &[false],
                t: 2,
            },
            0.5,
            0.99,
        );
        assert!(
            (y[0] - 2.5).abs() < 1e-6 && (y[1] - 4.0).abs() < 1e-6,
            "{y:?}"
        );
    }
    /// On-policy data (π = b, and π > b, whose trace is clipped to 1) with `V'(x_{t+1})`
    /// equal to `Q'(x_{t+1}, a_{t+1})`: the traces are λ and Retrace is the λ-return, here
    /// computed as its definition, the (1 − λ)λ^(n−1)-weighted mix of n-step returns with
    /// the rest of the weight on the full Monte Carlo return of a terminated episode.
    #[test]
    fn on_policy_retrace_is_the_lambda_return() {
        let (gamma, lambda) = (0.9f64, 0.7f64);
        let reward = [0.5, -1.0, 2.0, 0.25, 1.0];
        let q = [0.3, 1.1, -0.4, 0.9, 0.6];
        let len = reward.len();
        // V'(x_{t+1}) = Q'(x_{t+1}, a_{t+1}); the last step terminates
        let v_next: Vec<f32> = (0..len)
            .map(|t| if t + 1 < len { q[t + 1] } else { 0.0 })
            .collect();
        let n_step = |t: usize, n: usize| -> f64 {
            let mut g = 0.0;
            for j in 0..n {
                g += gamma.powi(j as i32) * reward[t + j] as f64;
            }
            if t + n < len {
                g += gamma.powi(n as i32) * q[t + n] as f64;
            }
            g
        };
        let lambda_return = |t: usize| -> f64 {
            let rest = len - t;
            let mixed: f64 = (1..rest)
                .map(|n| (1.0 - lambda) * lambda.powi(n as i32 - 1) * n_step(t, n))
                .sum();
            mixed + lambda.powi(rest as i32 - 1) * n_step(t, rest)
        };
        for log_ratio in [[0.0f32; 5], [0.0, 0.7, 2.0, 0.1, 3.0]] {
            let y = retrace_targets(
                &RetraceInputs {
                    reward: &reward,
                    q_taken: &q,
                    v_next: &v_next,
                    log_ratio: &log_ratio,
                    lens: &[len],
                    terminated: &[true],
                    t: len,
                },
                gamma as f32,
                lambda as f32,
            );
            for (t, got) in y.iter().enumerate() {
                let want = lambda_return(t);
                assert!(
                    (*got as f64 - want).abs() < 1e-5,
                    "t={t}: {got} vs λ-return {want}"
                );
            }
        }
    }
}
