//! The losses of RP-BBAC and the SAC family as pure functions of tensors, one per equation.
//! The learners ([`super::sac`], [`super::rpbbac`]) only gather their inputs and schedule the
//! steps; what is minimised is written here. Targets and critic values read by an actor are
//! constants (`inner` / `no_grad`) at the call site.
use burn::prelude::*;

/// Every member's squared Bellman error, `½ Σ_l mean_i (Q_l(s_i, a_i) − y_{l,i})²`: the SAC
/// critic loss (Haarnoja et al. 2018, eq. 5, summed over the two Q's) and the fit term of
/// eq. 3.23. `q`: `[L, B, 1]`; `y`: `[L, B, 1]`, or `[1, B, 1]` for one target shared by all.
pub fn ensemble_bellman_loss(q: Tensor<3>, y: Tensor<3>) -> Tensor<1> {
    (q - y)
        .square()
        .mean_dim(1)
        .sum()
        .reshape([1])
        .mul_scalar(0.5)
}

/// Eq. 3.23 as a minibatch loss: the Bellman fit plus the prior pull towards each member's
/// anchor, `½ Σ_l mean (B̂ψ_l − y_l)² + ½σ²λ Σ_l ‖ψ_l − (φ0 + ε_l)‖²`, with λ = 1/σ0².
/// `anchor_distance` is `Σ_l ‖ψ_l − (φ0 + ε_l)‖²` ([`super::params::sq_distance`]).
pub fn anchored_critic_loss(
    q: Tensor<3>,
    y: Tensor<3>,
    anchor_distance: Tensor<1>,
    prior_scale: f64,
    reg_weight: f64,
) -> Tensor<1> {
    ensemble_bellman_loss(q, y) + anchor_distance.mul_scalar(0.5 * prior_scale.powi(2) * reg_weight)
}

/// The soft Bellman target `y = r + γ(1 − d)(Q̂(s', a') − α log π(a'|s'))`, a' ~ π(·|s')
/// (Haarnoja et al. 2018, eq. 3; `q_next` is the double-min for SAC): `[B, 1]`.
pub fn soft_bellman_target(
    reward: Tensor<2>,
    not_done: Tensor<2>,
    q_next: Tensor<2>,
    log_prob_next: Tensor<2>,
    alpha: f64,
    gamma: f64,
) -> Tensor<2> {
    let soft_next = q_next - log_prob_next.mul_scalar(alpha);
    reward + not_done * soft_next.mul_scalar(gamma)
}

/// Eq. 3.23's bootstrap target per member, `y_l = r + γ(1 − d) Q̂ω_l(s', a'_l)`,
/// a'_l ~ π_θl(·|s'). `reward`, `not_done`: `[B, 1]`; `q_next`: `[L, B, 1]` -> `[L, B, 1]`.
pub fn bootstrap_target(
    reward: Tensor<2>,
    not_done: Tensor<2>,
    q_next: Tensor<3>,
    gamma: f64,
) -> Tensor<3> {
    let b = reward.dims()[0];
    let r = reward.reshape([1, b, 1]);
    let nd = not_done.reshape([1, b, 1]);
    r + nd * q_next.mul_scalar(gamma)
}

/// Eq. 3.25 for every member at once: each exploration actor ascends its own critic,
/// `−Σ_l mean_i B̂ψ_l(s_i, a_{l,i})` with a_l ~ π_θl(·|s) reparameterised. `q`: `[L, B, 1]`
/// from a critic that carries no gradient.
pub fn exploration_actors_loss(q: Tensor<3>) -> Tensor<1> {
    -q.mean_dim(1).sum().reshape([1])
}

/// A regularised policy loss `mean[ρ(s, a) − Q(s, a)]`, a ~ π(·|s) reparameterised: SAC's
/// actor and eq. 3.26 with the entropy penalty `ρ = α log π(a|s)`, APES's eq. 4.4 with the KL
/// penalty `ρ = α(log π(a|s) − log π0(a|s))`. `penalty`, `q`: `[B, 1]`.
pub fn regularised_policy_loss(penalty: Tensor<2>, q: Tensor<2>) -> Tensor<1> {
    (penalty - q).mean()
}

/// SAC's temperature loss `−log α · mean(log π(a|s) + H̄)` (Haarnoja et al. 2018b, eq. 18):
/// α grows while the policy's entropy is below the target H̄. `log_prob` enters as a constant.
pub fn temperature_loss(
    log_alpha: Tensor<1>,
    log_prob: Tensor<2>,
    target_entropy: f64,
) -> Tensor<1> {
    let gap = log_prob.inner().add_scalar(target_entropy).mean();
    -(log_alpha * gap)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensors::{matrix, to_vec};

    /// Each loss against its formula evaluated by hand on a 2-member, 2-sample case.
    #[test]
    fn losses_match_hand_computed_values() {
        let d = Device::flex();
        let q = Tensor::<1>::from_floats([1.0, 2.0, 0.5, -1.0], &d).reshape([2, 2, 1]);
        let y = Tensor::<1>::from_floats([0.0, 1.0, 0.5, 1.0], &d).reshape([2, 2, 1]);
        // ½[(1 + 1)/2 + (0 + 4)/2] = 1.5
        let l = to_vec(ensemble_bellman_loss(q.clone(), y.clone()));
        assert!((l[0] - 1.5).abs() < 1e-6, "{l:?}");
        // + ½ · 2² · 0.25 · 3 = 1.5
        let dist = Tensor::<1>::from_floats([3.0], &d);
        let l = to_vec(anchored_critic_loss(q.clone(), y, dist, 2.0, 0.25));
        assert!((l[0] - 3.0).abs() < 1e-6, "{l:?}");
        // mean over B of −(sum over members) = −(1 + 2 + 0.5 − 1)/2 = −1.25
        let l = to_vec(exploration_actors_loss(q.clone()));
        assert!((l[0] + 1.25).abs() < 1e-6, "{l:?}");
        let (r, nd) = (
            matrix(vec![1.0, -1.0], 2, 1, &d),
            matrix(vec![1.0, 0.0], 2, 1, &d),
        );
        // 1 + 0.5·(2 − 0.1·(−3)) = 2.15; terminal: −1
        let y = to_vec(soft_bellman_target(
            r.clone(),
            nd.clone(),
            matrix(vec![2.0, 7.0], 2, 1, &d),
            matrix(vec![-3.0, 4.0], 2, 1, &d),
            0.1,
            0.5,
        ));
        assert!(
            (y[0] - 2.15).abs() < 1e-6 && (y[1] + 1.0).abs() < 1e-6,
            "{y:?}"
        );
        // member 1, sample 0: 1 + 0.5 · 0.5
        let y = to_vec(bootstrap_target(r, nd, q, 0.5));
        assert!(
            (y[2] - 1.25).abs() < 1e-6 && (y[3] + 1.0).abs() < 1e-6,
            "{y:?}"
        );
        let l = to_vec(regularised_policy_loss(
            matrix(vec![0.5, 1.5], 2, 1, &d),
            matrix(vec![2.0, 1.0], 2, 1, &d),
        ));
        assert!((l[0] + 0.5).abs() < 1e-6, "{l:?}");
        // −log α · mean(log π + H̄) = −0.5 · ((−2 + 1) + (0 + 1))/2 = 0
        let l = to_vec(temperature_loss(
            Tensor::<1>::from_floats([0.5], &d),
            matrix(vec![-2.0, 0.0], 2, 1, &d),
            1.0,
        ));
        assert!(l[0].abs() < 1e-6, "{l:?}");
    }
}
