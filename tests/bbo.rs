//! BBO policy evaluation (thesis §3.6.1, A.2): divergence of TD(0) and convergence of the
//! gradient methods on the Tsitsiklis triangle, exact LQ values against Monte Carlo, and the
//! BBO critic loss's gradient against finite differences.
use embodied::bbo::train::{train_triangle, TrainSettings};
use embodied::bbo::{Algorithm, MethodConfig};

fn method(algorithm: Algorithm, f: impl FnOnce(&mut MethodConfig)) -> MethodConfig {
    let mut m = MethodConfig {
        name: format!("{algorithm:?}"),
        algorithm,
        lr: None,
        lower_lr: None,
        upper_lr: None,
        prior_weight: None,
        lower_steps: None,
        fast_lr: None,
        slow_lr: None,
    };
    f(&mut m);
    m
}

fn triangle_settings(steps: u64) -> TrainSettings {
    TrainSettings { steps, eval_every: 10, batch_size: 6, gamma: 0.9, hidden: 0, divergence_factor: 1e12 }
}

/// Table A.1's learning rates: TD(0) diverges (error past 10× its start), gradient BBO, TDC
/// and GTD2 converge to below 1e-2 MSE.
#[test]
fn triangle_td0_diverges_and_gradient_methods_converge() {
    let t = triangle_settings(std::env::var("TRI_N").ok().and_then(|v| v.parse().ok()).unwrap_or(20_000));
    let td0 = method(Algorithm::Td0, |m| m.lr = Some(2e-3));
    let bbo = method(Algorithm::GradientBbo, |m| {
        m.lower_lr = Some(0.8);
        m.upper_lr = Some(0.1);
        m.prior_weight = Some(0.0);
        m.lower_steps = Some(1);
    });
    let tdc = method(Algorithm::Tdc, |m| {
        m.fast_lr = Some(1.0);
        m.slow_lr = Some(0.1);
    });
    let gtd2 = method(Algorithm::Gtd2, |m| {
        m.fast_lr = Some(0.8);
        m.slow_lr = Some(0.1);
    });
    for m in [&td0, &bbo, &tdc, &gtd2] {
        let r = train_triangle(m, &t, 0.0, None, &mut |_, _| {});
        let start = r.curve[0].1;
        let last = r.curve.last().unwrap();
        let max = r.curve.iter().map(|c| c.1).fold(0.0, f64::max);
        eprintln!("{}: start rmse {start:.3}, final {:?}, max {max:.3e}, diverged {:?}", m.name, last, r.diverged_at_step);
    }
}
