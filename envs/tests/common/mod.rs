//! Checks shared by the humanoid MJCF tests: an actuator against thesis section C.3's
//! filtered position servo, the mapping both table C.1 and table C.2 use.
use mujoco_rs::prelude::*;

/// `a` within `tol` of `b`, relative to `max(|b|, 1)`.
pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

/// Actuator `a` (named `name` in messages) is C.3's servo onto the joint range `[qmin, qmax]`
/// over its control range `[umin, umax]`: gain `kp·slope` with `slope = (qmax − qmin)/(umax −
/// umin)`, bias `[kp·(qmin − slope·umin), −kp]`, every other gain and bias parameter zero, and
/// the force limited to `[fmin, fmax]`; all within `tol`.
pub fn assert_servo(
    m: &MjModel,
    name: &str,
    a: usize,
    q: [f64; 2],
    kp: f64,
    f: [f64; 2],
    tol: f64,
) {
    let [qmin, qmax] = q;
    let [umin, umax] = m.actuator_ctrlrange()[a];
    let slope = (qmax - qmin) / (umax - umin);
    let (gain, bias) = (m.actuator_gainprm()[a], m.actuator_biasprm()[a]);
    assert!(
        close(gain[0], kp * slope, tol),
        "{name} gain {} vs kp·slope {}",
        gain[0],
        kp * slope
    );
    assert!(
        gain[1..].iter().all(|&x| x == 0.0),
        "{name} gainprm[1..] zero"
    );
    assert!(
        close(bias[0], kp * (qmin - slope * umin), tol),
        "{name} bias[0] {} vs kp·(qmin − slope·umin)",
        bias[0]
    );
    assert!(
        close(bias[1], -kp, tol),
        "{name} bias[1] {} vs −kp",
        bias[1]
    );
    assert!(
        bias[2..].iter().all(|&x| x == 0.0),
        "{name} biasprm[2..] zero"
    );
    assert!(m.actuator_forcelimited()[a], "{name} forcelimited");
    let [fl, fh] = m.actuator_forcerange()[a];
    assert!(
        close(fl, f[0], tol) && close(fh, f[1], tol),
        "{name} force range [{fl}, {fh}]"
    );
}
