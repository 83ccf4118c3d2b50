//! The seed-batched trainer: every seed of one method trained together, each on its own
//! dataset and minibatch stream, with the value network's forward and backward passes written
//! out over flat `f32` buffers (GEMM for wide inputs, fused per-row loops for narrow ones).
//!
//! Why not burn here: the per-step work is a one-hidden-layer net on 512 rows, so a burn step
//! is dominated by per-op overhead (autodiff graph, allocation, dispatch), which batching seeds
//! into one tensor only amortises while the activations still fit the cache. Writing the two
//! layers' derivatives by hand removes the overhead, and running each seed's whole step on one
//! core (seeds spread over the cores) keeps every seed's numbers independent of how many seeds
//! run beside it: a seed trained in a batch equals, bit for bit, the seed trained alone
//! (tested). The burn learners ([`super::gradient_bbo`], [`super::direct_bbo`], [`super::tdc`])
//! stay the autodiff reference the hand-written passes are checked against.
//!
//! Parameters are flat in [`super::value_net::Theta::to_vec`]'s order: `w1` row-major
//! `[d, h]`, `b1 [h]`, `w2 [h]`, `b2 [1]`.
use rand::{rngs::StdRng, Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use envs::policy_eval::Transitions;

use super::gradient_bbo::{LowerLevel, UpperStep};
use super::tdc::GradientTd;
use super::{Algorithm, PriorForm};

pub use super::value_net::Geometry;

/// `dst[m×n] (+)= a[m×k] · b[k×n]`, row-major `dst`, `a` and `b` given with their row and
/// column strides; on the calling thread. matrixmultiply packs both operands into its own
/// aligned buffers, so the result does not depend on where the inputs live (gemm's kernels
/// do, which made a resumed run differ in the last bit).
#[allow(clippy::too_many_arguments)]
fn matmul(
    dst: &mut [f32],
    (m, n, k): (usize, usize, usize),
    a: &[f32],
    (a_rs, a_cs): (usize, usize),
    b: &[f32],
    (b_rs, b_cs): (usize, usize),
    accumulate: bool,
) {
    assert!(dst.len() >= m * n, "matmul: dst too small");
    if m == 0 || n == 0 {
        return;
    }
    assert!(
        a.len() > (m - 1) * a_rs + (k.max(1) - 1) * a_cs,
        "matmul: a too small"
    );
    assert!(
        b.len() > (k.max(1) - 1) * b_rs + (n - 1) * b_cs,
        "matmul: b too small"
    );
    // SAFETY: the asserts above keep every index the product touches inside the three slices,
    // and `dst` is borrowed mutably, so it aliases neither input.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            a_rs as isize,
            a_cs as isize,
            b.as_ptr(),
            b_rs as isize,
            b_cs as isize,
            if accumulate { 1.0 } else { 0.0 },
            dst.as_mut_ptr(),
            n as isize,
            1,
        )
    }
}

/// σ applied in place to the pre-activations (rows of `h`).
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+avx512f+avx512vl+avx2+fma"))]
fn activate(z: &mut [f32], tanh: bool) {
    sigma(z, tanh);
}

/// `σ'` from the activation `a = σ(z)`: `1 − a²` (tanh) or `1[a > 0]` (ReLU).
#[inline(always)]
fn dsigma(a: f32, tanh: bool) -> f32 {
    if tanh {
        1.0 - a * a
    } else if a > 0.0 {
        1.0
    } else {
        0.0
    }
}

/// Row dot products `out_i = Σ_j m_ij v_j + c` of a row-major `[rows, v.len()]` matrix.
fn rows_dot(m: &[f32], v: &[f32], c: f32, out: &mut [f32]) {
    let n = out.len();
    matmul(out, (n, 1, v.len()), m, (v.len(), 1), v, (1, 1), false);
    out.iter_mut().for_each(|o| *o += c);
}

/// Inputs up to this size take the fused per-row passes ([`forward_row`], [`fit_rows`]):
/// their first layer is too thin for a GEMM to pay (Puddle World and Mountain Car have 2).
const FUSED_MAX_D: usize = 8;

/// The forward pass on `n` rows of `x`: activations into `a` (`[n, h]`), values into `v`.
fn forward(g: &Geometry, p: &[f32], x: &[f32], a: &mut [f32], v: &mut [f32]) {
    let n = v.len();
    let (w1, b1, w2, b2) = g.split(p);
    let a = &mut a[..n * g.h];
    if g.d <= FUSED_MAX_D {
        for ((row, xi), vi) in a
            .chunks_exact_mut(g.h)
            .zip(x.chunks_exact(g.d))
            .zip(v.iter_mut())
        {
            *vi = forward_row(g, w1, b1, w2, b2, xi, row);
        }
        return;
    }
    a.chunks_exact_mut(g.h).for_each(|r| r.copy_from_slice(b1));
    matmul(a, (n, g.h, g.d), x, (g.d, 1), w1, (g.h, 1), true);
    activate(a, g.tanh);
    rows_dot(a, w2, b2, v);
}

/// One row's activations `σ(W1ᵀx + b1)` into `row`; returns `V̂(x)`.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+avx512f+avx512vl+avx2+fma"))]
fn forward_row(
    g: &Geometry,
    w1: &[f32],
    b1: &[f32],
    w2: &[f32],
    b2: f32,
    x: &[f32],
    row: &mut [f32],
) -> f32 {
    row.copy_from_slice(b1);
    for (k, &xk) in x.iter().enumerate() {
        row.iter_mut()
            .zip(&w1[k * g.h..(k + 1) * g.h])
            .for_each(|(r, &w)| *r += xk * w);
    }
    sigma(row, g.tanh);
    dot(row, w2) + b2
}

/// σ in place: ReLU or tanh (as `1 − 2/(e^{2z} + 1)`, the burn reference's form, with
/// [`exp_lanes`] in place of libm's scalar `expf`, which `perf` put at 28.5 % of TDC's step).
#[inline(always)]
fn sigma(z: &mut [f32], tanh: bool) {
    if tanh {
        z.iter_mut()
            .for_each(|x| *x = 1.0 - 2.0 / (exp_lanes(2.0 * *x) + 1.0));
    } else {
        z.iter_mut().for_each(|x| *x = x.max(0.0));
    }
}

/// `e^x` without a call or a branch, so that a loop over it vectorises in the AVX2/AVX-512
/// clones of its callers (a SIMD crate's lane type picks its instructions from the build's
/// baseline target instead). Cephes' `expf`: `x = n ln 2 + r`, |r| ≤ ln 2 / 2, with ln 2 split in
/// two so that `r` is exact, a degree-7 polynomial for `e^r` and `2^n` put into the exponent
/// bits; within 2 ulp of the correctly rounded value (tested). Arguments are clamped to where
/// `2^n` is a normal number, `[−87, 88]`: below, `e^x` < 1.7e-38 and the tanh above is −1
/// either way; above, `2/(e^x + 1)` < 1.2e-38 and tanh is 1. NaN stays NaN.
#[inline(always)]
fn exp_lanes(x: f32) -> f32 {
    // 1.5 · 2^23: adding it rounds to the nearest integer and leaves that integer in the low
    // mantissa bits.
    const SHIFT: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let shifted = x * std::f32::consts::LOG2_E + SHIFT;
    let n = shifted - SHIFT;
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let p = 1.987_569_1e-4;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 0.166_666_65;
    let p = p * r + 0.5;
    let e_r = p * r * r + r + 1.0;
    let n_int = shifted.to_bits() as i32 - SHIFT.to_bits() as i32;
    e_r * f32::from_bits(((n_int + 127) as u32) << 23)
}

/// `Σ a_j b_j` with 16 partial sums (so it vectorises).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..16 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// The fused fit of small inputs: for every row its activations (one row in L1 at a time),
/// `c = k (V̂(x) − y)`, and `grad += c ∇V̂(x)`, without storing the batch's activations.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+avx512f+avx512vl+avx2+fma"))]
fn fit_rows(
    g: &Geometry,
    p: &[f32],
    x: &[f32],
    y: &[f32],
    k: f32,
    bufs: &mut [f32],
    grad: &mut [f32],
) {
    let (w1, b1, w2, b2) = g.split(p);
    let (gw1, gb1, gw2, gb2) = g.split_mut(grad);
    let (row, dz) = bufs.split_at_mut(g.h);
    let dz = &mut dz[..g.h];
    for (xi, &yi) in x.chunks_exact(g.d).zip(y) {
        let v = forward_row(g, w1, b1, w2, b2, xi, row);
        let c = k * (v - yi);
        *gb2 += c;
        for ((d, &a), &w) in dz.iter_mut().zip(row.iter()).zip(w2) {
            *d = c * w * dsigma(a, g.tanh);
        }
        gb1.iter_mut().zip(dz.iter()).for_each(|(o, &d)| *o += d);
        gw2.iter_mut()
            .zip(row.iter())
            .for_each(|(o, &a)| *o += c * a);
        for (kk, &xk) in xi.iter().enumerate() {
            gw1[kk * g.h..(kk + 1) * g.h]
                .iter_mut()
                .zip(dz.iter())
                .for_each(|(o, &d)| *o += xk * d);
        }
    }
}

/// Accumulates into `grad` the gradient of `Σ_i c_i V̂(x_i)` given the forward pass's
/// activations `a`: `∂w2 = aᵀc`, `∂b2 = Σc`, `∂z = σ'(z) ⊙ c w2ᵀ` (kept in `dz`),
/// `∂W1 = xᵀ∂z`, `∂b1 = Σ_i ∂z_i`.
fn backward(
    g: &Geometry,
    p: &[f32],
    x: &[f32],
    a: &[f32],
    c: &[f32],
    dz: &mut [f32],
    grad: &mut [f32],
) {
    let n = c.len();
    let w2 = g.split(p).2;
    let dz = &mut dz[..n * g.h];
    dz_of(a, c, w2, g.tanh, dz);
    accumulate(g, x, a, c, dz, grad);
}

/// `dz_ij = c_i w2_j σ'(a_ij)`.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+avx512f+avx512vl+avx2+fma"))]
fn dz_of(a: &[f32], c: &[f32], w2: &[f32], tanh: bool, dz: &mut [f32]) {
    let h = w2.len();
    for ((dr, ar), &ci) in dz.chunks_exact_mut(h).zip(a.chunks_exact(h)).zip(c) {
        for ((d, &aj), &wj) in dr.iter_mut().zip(ar).zip(w2) {
            *d = ci * wj * dsigma(aj, tanh);
        }
    }
}

/// `grad += [xᵀdz, Σ_i dz_i, aᵀc, Σc]`: the parameter gradient of a pass whose pre-activation
/// gradient is `dz` and whose output coefficients are `c`.
fn accumulate(g: &Geometry, x: &[f32], a: &[f32], c: &[f32], dz: &[f32], grad: &mut [f32]) {
    let n = c.len();
    let (gw1, gb1, gw2, gb2) = g.split_mut(grad);
    matmul(gw1, (g.d, g.h, n), x, (1, g.d), dz, (g.h, 1), true);
    colsum(dz, gb1);
    matmul(gw2, (g.h, 1, n), a, (1, g.h), c, (1, 1), true);
    *gb2 += c.iter().sum::<f32>();
}

/// `out_j += Σ_i m_ij` of a row-major `[rows, out.len()]` matrix.
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+avx512f+avx512vl+avx2+fma"))]
fn colsum(m: &[f32], out: &mut [f32]) {
    for r in m.chunks_exact(out.len()) {
        out.iter_mut().zip(r).for_each(|(o, x)| *o += x);
    }
}

/// Adam (Kingma & Ba 2015) with burn's defaults (β1 0.9, β2 0.999) and ε = 1e-8, in burn's
/// arithmetic: `θ ← θ − lr · m √(1−β2ᵗ)/(1−β1ᵗ) / (√v + ε√(1−β2ᵗ))`.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Adam {
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
}

impl Adam {
    const B1: f32 = 0.9;
    const B2: f32 = 0.999;
    const EPS: f32 = 1e-8;

    /// One step of `p` along the gradient `g` at rate `lr`.
    pub fn step(&mut self, p: &mut [f32], g: &[f32], lr: f32) {
        if self.m.is_empty() {
            self.m = vec![0.0; p.len()];
            self.v = vec![0.0; p.len()];
        }
        self.t += 1;
        let bc2 = (1.0 - Self::B2.powi(self.t)).sqrt();
        let k = bc2 / (1.0 - Self::B1.powi(self.t));
        adam_kernel(p, g, &mut self.m, &mut self.v, lr, k, Self::EPS * bc2);
    }
}

#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+avx512f+avx512vl+avx2+fma"))]
fn adam_kernel(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], lr: f32, k: f32, eps: f32) {
    let (b1, b2) = (Adam::B1, Adam::B2);
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m = b1 * *m + (1.0 - b1) * g;
        *v = b2 * *v + (1.0 - b2) * g * g;
        *p -= lr * (*m * k / (v.sqrt() + eps));
    }
}

/// `grad += prior_weight · ∇ (squared distance of p from phi0)` in the given form.
fn add_prior(
    g: &Geometry,
    p: &[f32],
    phi0: &[f32],
    weight: f64,
    form: PriorForm,
    grad: &mut [f32],
) {
    if weight == 0.0 {
        return;
    }
    let sizes = [g.d * g.h, g.h, g.h, 1];
    let mut start = 0;
    for size in sizes {
        // ∇ Σ (p − φ0)² = 2(p − φ0); the per-tensor mean divides by the tensor's size
        let k = match form {
            PriorForm::FullVector => 2.0 * weight,
            PriorForm::PerTensorMean => 2.0 * weight / size as f64,
        } as f32;
        let r = start..start + size;
        for ((o, &a), &b) in grad[r.clone()].iter_mut().zip(&p[r.clone()]).zip(&phi0[r]) {
            *o += k * (a - b);
        }
        start += size;
    }
}

/// A minibatch gathered into flat buffers.
#[derive(Default)]
struct Minibatch {
    x: Vec<f32>,
    x2: Vec<f32>,
    r: Vec<f32>,
    nd: Vec<f32>,
}

impl Minibatch {
    /// `n` transitions drawn uniformly with replacement, in the order (and with the draws)
    /// of [`super::Batch::sample`].
    fn sample(&mut self, data: &Transitions, n: usize, rng: &mut StdRng) {
        let d = data.obs_dim;
        self.x.clear();
        self.x2.clear();
        self.r.clear();
        self.nd.clear();
        for _ in 0..n {
            let i = rng.random_range(0..data.len());
            self.x.extend_from_slice(&data.obs[i * d..(i + 1) * d]);
            self.x2
                .extend_from_slice(&data.next_obs[i * d..(i + 1) * d]);
            self.r.push(data.reward[i]);
            self.nd.push(1.0 - data.terminal[i]);
        }
    }
}

/// Per-seed scratch buffers (not part of a checkpoint).
#[derive(Default)]
pub struct Work {
    batch: Minibatch,
    a: Vec<f32>,
    a2: Vec<f32>,
    aw: Vec<f32>,
    dz: Vec<f32>,
    dz2: Vec<f32>,
    v: Vec<f32>,
    v2: Vec<f32>,
    c: Vec<f32>,
    c2: Vec<f32>,
    c3: Vec<f32>,
    ew2: Vec<f32>,
    grad: Vec<f32>,
    grad2: Vec<f32>,
}

impl Work {
    fn size(&mut self, g: &Geometry, n: usize) {
        let m = n * g.h;
        for b in [&mut self.a, &mut self.a2, &mut self.aw, &mut self.dz2] {
            b.resize(m, 0.0);
        }
        // the fused fit borrows two rows of it
        self.dz.resize(m.max(2 * g.h), 0.0);
        for b in [
            &mut self.v,
            &mut self.v2,
            &mut self.c,
            &mut self.c2,
            &mut self.c3,
        ] {
            b.resize(n, 0.0);
        }
    }
}

/// One seed's learner: its parameters and optimiser states (what a checkpoint holds).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SeedLearner {
    /// The value estimate: ω (gradient and direct BBO, TD(0)) or θ (TDC, GTD2).
    pub value: Vec<f32>,
    /// ψ (gradient BBO's operator) or w (TDC's/GTD2's auxiliary weights); empty otherwise.
    pub aux: Vec<f32>,
    /// The prior's centre φ0 (the initial parameters).
    pub phi0: Vec<f32>,
    /// Adam of `value`.
    pub value_adam: Adam,
    /// Adam of `aux`.
    pub aux_adam: Adam,
}

/// The minibatch generator of training step `step` (1-based) of seed `seed`: a function of
/// the two alone, so a resumed run and a seed trained in any batch see the same minibatches.
pub fn step_rng(seed: u64, step: u64) -> StdRng {
    let mix = seed
        .wrapping_mul(0x2545_F491_4F6C_DD1D)
        .wrapping_add(step.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        ^ 0xb0b0;
    StdRng::seed_from_u64(mix)
}

/// A method's update rule on flat parameters, with everything a step needs besides the seed's
/// state: the algorithm's settings, the geometry, the discount and the batch size.
pub struct Rule<'a> {
    /// The algorithm.
    pub algorithm: &'a Algorithm,
    /// The network.
    pub geometry: Geometry,
    /// Discount.
    pub gamma: f64,
    /// Minibatch size.
    pub batch_size: usize,
}

impl Rule<'_> {
    /// The learner of one seed starting from parameters `init`.
    pub fn init(&self, init: Vec<f32>) -> SeedLearner {
        let aux = match self.algorithm {
            Algorithm::GradientBbo(_) => init.clone(),
            Algorithm::Tdc(_) | Algorithm::Gtd2(_) => vec![0.0; init.len()],
            Algorithm::DirectBbo(_) | Algorithm::Td0(_) => vec![],
        };
        SeedLearner {
            phi0: init.clone(),
            value: init,
            aux,
            value_adam: Adam::default(),
            aux_adam: Adam::default(),
        }
    }

    /// Training step `step` of a seed on its dataset: the same update as the burn learner of
    /// the algorithm, on the minibatches of [`step_rng`].
    pub fn step(
        &self,
        l: &mut SeedLearner,
        w: &mut Work,
        data: &Transitions,
        seed: u64,
        step: u64,
    ) {
        let g = &self.geometry;
        let n = self.batch_size;
        w.size(g, n);
        let mut rng = step_rng(seed, step);
        match self.algorithm {
            Algorithm::GradientBbo(s) => {
                let LowerLevel::Steps {
                    lower_lr,
                    lower_steps,
                } = s.lower_level
                else {
                    unreachable!("bbo_eval refuses the exact lower level for networks")
                };
                for _ in 0..lower_steps {
                    w.batch.sample(data, n, &mut rng);
                    // fast step, eq. 3.27: Adam on mean (y − B̂ψ(s))² + prior, y from ω
                    self.targets(&l.value, w);
                    self.fit_step(&l.aux, &l.phi0, s.prior_weight, s.prior_form, w);
                    let lr = lower_lr as f32;
                    l.aux_adam.step(&mut l.aux, &w.grad, lr);
                }
                // slow step, eq. 3.28
                match s.upper_step {
                    UpperStep::Polyak => {
                        let b = s.upper_lr as f32;
                        for (o, &p) in l.value.iter_mut().zip(&l.aux) {
                            *o += b * (p - *o);
                        }
                    }
                    UpperStep::Adam => {
                        w.grad.clear();
                        w.grad
                            .extend(l.value.iter().zip(&l.aux).map(|(o, p)| o - p));
                        l.value_adam.step(&mut l.value, &w.grad, s.upper_lr as f32);
                    }
                }
            }
            Algorithm::DirectBbo(_) | Algorithm::Td0(_) => {
                let (lr, prior, form) = match self.algorithm {
                    Algorithm::DirectBbo(s) => (s.lr, s.prior_weight, s.prior_form),
                    Algorithm::Td0(s) => (s.lr, 0.0, PriorForm::FullVector),
                    _ => unreachable!(),
                };
                w.batch.sample(data, n, &mut rng);
                // semi-gradient: targets from ω itself, held fixed
                self.targets(&l.value, w);
                self.fit_step(&l.value, &l.phi0, prior, form, w);
                l.value_adam.step(&mut l.value, &w.grad, lr as f32);
            }
            Algorithm::Tdc(s) | Algorithm::Gtd2(s) => {
                let kind = match self.algorithm {
                    Algorithm::Tdc(_) => GradientTd::Tdc,
                    _ => GradientTd::Gtd2,
                };
                w.batch.sample(data, n, &mut rng);
                self.gradient_td_directions(&l.value, &l.aux, kind, w);
                l.value_adam.step(&mut l.value, &w.grad, s.slow_lr as f32);
                l.aux_adam.step(&mut l.aux, &w.grad2, s.fast_lr as f32);
            }
        }
    }

    /// `w.c = r + γ(1 − d) V̂_target(s')` of the batch in `w`.
    fn targets(&self, target: &[f32], w: &mut Work) {
        let g = &self.geometry;
        forward(g, target, &w.batch.x2, &mut w.a2, &mut w.v2);
        let gamma = self.gamma as f32;
        for (((c, &r), &nd), &v) in w.c.iter_mut().zip(&w.batch.r).zip(&w.batch.nd).zip(&w.v2) {
            *c = r + gamma * nd * v;
        }
    }

    /// `w.grad = ∇_p [mean (y − V̂_p(s))² + prior]`, targets `y` in `w.c`.
    fn fit_step(&self, p: &[f32], phi0: &[f32], prior: f64, form: PriorForm, w: &mut Work) {
        let g = &self.geometry;
        let n = self.batch_size;
        let k = 2.0 / n as f32;
        w.grad.clear();
        w.grad.resize(g.len(), 0.0);
        if g.d <= FUSED_MAX_D {
            fit_rows(g, p, &w.batch.x, &w.c, k, &mut w.dz[..2 * g.h], &mut w.grad);
        } else {
            forward(g, p, &w.batch.x, &mut w.a, &mut w.v);
            for (c, &v) in w.c.iter_mut().zip(&w.v) {
                *c = k * (v - *c);
            }
            backward(g, p, &w.batch.x, &w.a, &w.c, &mut w.dz, &mut w.grad);
        }
        add_prior(g, p, phi0, prior, form, &mut w.grad);
    }

    /// TDC's / GTD2's descent directions of θ (into `w.grad`) and of w (`w.grad2`): the
    /// negated ascent directions of [`super::tdc`]'s module doc, batch means, with `φᵀw` the
    /// Jacobian-vector product and `∇(φᵀw)` its derivative written out:
    /// `u = σ(z)ᵀw_w2 + (σ'(z) ⊙ (xᵀw_W1 + w_b1))ᵀ w2 + w_b2`,
    /// `∂u/∂w2_j = σ'_j a_j`, `∂u/∂z_j = σ'_j w_w2_j + σ''_j a_j w2_j` (`a = xᵀw_W1 + w_b1`).
    fn gradient_td_directions(&self, theta: &[f32], aux: &[f32], kind: GradientTd, w: &mut Work) {
        let g = &self.geometry;
        let n = self.batch_size;
        let gamma = self.gamma as f32;
        let (_, _, w2, _) = g.split(theta);
        let (ww1, wb1, ww2, wb2) = g.split(aux);
        forward(g, theta, &w.batch.x, &mut w.a, &mut w.v);
        forward(g, theta, &w.batch.x2, &mut w.a2, &mut w.v2);
        // aw = x w_W1 + w_b1
        w.aw.chunks_exact_mut(g.h)
            .for_each(|r| r.copy_from_slice(wb1));
        matmul(
            &mut w.aw,
            (n, g.h, g.d),
            &w.batch.x,
            (g.d, 1),
            ww1,
            (g.h, 1),
            true,
        );
        let inv_n = 1.0 / n as f32;
        for i in 0..n {
            let (a, aw) = (&w.a[i * g.h..(i + 1) * g.h], &w.aw[i * g.h..(i + 1) * g.h]);
            let mut u = wb2;
            for j in 0..g.h {
                u += a[j] * ww2[j] + dsigma(a[j], g.tanh) * aw[j] * w2[j];
            }
            let delta = w.batch.r[i] + gamma * w.batch.nd[i] * w.v2[i] - w.v[i];
            let c3 = delta - u;
            let c1 = match kind {
                GradientTd::Tdc => delta,
                GradientTd::Gtd2 => u,
            };
            // ascent = mean[c1 ∇V̂(s) − γ(1−d)u ∇V̂(s') − (δ − u)∇u]; descent = −ascent
            w.c[i] = -c1 * inv_n;
            w.c2[i] = gamma * w.batch.nd[i] * u * inv_n;
            w.c3[i] = c3 * inv_n;
        }
        w.grad.clear();
        w.grad.resize(g.len(), 0.0);
        w.grad2.clear();
        w.grad2.resize(g.len(), 0.0);
        // θ: −c1 ∇V̂(s) + c3 ∇u(s), on the rows of s
        w.ew2.clear();
        w.ew2.resize(g.h, 0.0);
        for i in 0..n {
            let (a, aw) = (&w.a[i * g.h..(i + 1) * g.h], &w.aw[i * g.h..(i + 1) * g.h]);
            let (c1, c3) = (w.c[i], w.c3[i]);
            let dr = &mut w.dz[i * g.h..(i + 1) * g.h];
            for j in 0..g.h {
                let s1 = dsigma(a[j], g.tanh);
                // σ'' from a = σ(z): −2a(1 − a²) for tanh, 0 for ReLU
                let s2 = if g.tanh { -2.0 * a[j] * s1 } else { 0.0 };
                dr[j] = c1 * s1 * w2[j] + c3 * (s1 * ww2[j] + s2 * aw[j] * w2[j]);
                w.ew2[j] += c3 * s1 * aw[j];
            }
        }
        accumulate(g, &w.batch.x, &w.a, &w.c, &w.dz, &mut w.grad);
        let gw2 = g.split_mut(&mut w.grad).2;
        gw2.iter_mut().zip(&w.ew2).for_each(|(o, e)| *o += e);
        // θ: +γ(1−d)u ∇V̂(s'), on the rows of s'
        backward(g, theta, &w.batch.x2, &w.a2, &w.c2, &mut w.dz2, &mut w.grad);
        // w: −mean (δ − u) ∇V̂(s)
        w.c3.iter_mut().for_each(|c| *c = -*c);
        backward(g, theta, &w.batch.x, &w.a, &w.c3, &mut w.dz, &mut w.grad2);
    }
}

/// `RMSE(V̂_p, V^π)` on `m` evaluation states `obs` (`[m, d]`) with values `values`.
pub fn rmse(g: &Geometry, p: &[f32], obs: &[f32], values: &[f64]) -> f64 {
    let m = values.len();
    let mut a = vec![0.0; m * g.h];
    let mut v = vec![0.0; m];
    forward(g, p, obs, &mut a, &mut v);
    let se: f64 = v
        .iter()
        .zip(values)
        .map(|(&p, &t)| (p as f64 - t).powi(2))
        .sum();
    (se / m.max(1) as f64).sqrt()
}

/// Runs `steps` consecutive training steps from `first` for every seed in parallel (one seed
/// per core at a time); `learners`, `works`, `data` and `seeds` are index-aligned.
pub fn advance(
    rule: &Rule<'_>,
    learners: &mut [&mut SeedLearner],
    works: &mut [Work],
    data: &[&Transitions],
    seeds: &[u64],
    first: u64,
    steps: u64,
) {
    learners
        .par_iter_mut()
        .zip(works.par_iter_mut())
        .zip(data.par_iter())
        .zip(seeds.par_iter())
        .for_each(|(((l, w), d), &seed)| {
            for s in first..first + steps {
                rule.step(l, w, d, seed, s);
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbo::reference::{rel_err, Reference};
    use crate::bbo::train::{train_batched, train_network, BatchState, SeedRun, TrainSettings};
    use crate::bbo::{DirectBboSettings, GradientBboSettings, Td0Settings, TdcSettings};
    use burn::prelude::Device;
    use envs::policy_eval::{EvalSet, PuddleWorld};

    const G: Geometry = Geometry {
        d: 2,
        h: 8,
        tanh: false,
    };

    fn gradient_bbo(upper_step: UpperStep, prior_form: PriorForm, lower_steps: usize) -> Algorithm {
        Algorithm::GradientBbo(GradientBboSettings {
            upper_lr: 0.05,
            upper_step,
            prior_weight: 0.3,
            prior_form,
            lower_level: LowerLevel::Steps {
                lower_lr: 1e-2,
                lower_steps,
            },
        })
    }

    fn every_algorithm() -> Vec<Algorithm> {
        let tdc = TdcSettings {
            fast_lr: 2e-3,
            slow_lr: 1e-3,
        };
        vec![
            gradient_bbo(UpperStep::Adam, PriorForm::FullVector, 3),
            gradient_bbo(UpperStep::Polyak, PriorForm::PerTensorMean, 2),
            Algorithm::DirectBbo(DirectBboSettings {
                lr: 1e-2,
                prior_weight: 0.2,
                prior_form: PriorForm::FullVector,
            }),
            Algorithm::Td0(Td0Settings { lr: 1e-2 }),
            Algorithm::Tdc(tdc.clone()),
            Algorithm::Gtd2(tdc),
        ]
    }

    /// The update of `a` on `g` with discount 0.9 and batches of 16.
    fn rule_of(a: &Algorithm, g: Geometry) -> Rule<'_> {
        Rule {
            algorithm: a,
            geometry: g,
            gamma: 0.9,
            batch_size: 16,
        }
    }

    /// Scratch buffers holding a batch of 16 drawn from `data` with `rng`.
    fn work_on(data: &Transitions, g: &Geometry, mut rng: StdRng) -> Work {
        let mut w = Work::default();
        w.size(g, 16);
        w.batch.sample(data, 16, &mut rng);
        w
    }

    fn puddle(n: usize, seed: u64) -> Transitions {
        PuddleWorld::default().dataset(n, &mut StdRng::seed_from_u64(seed))
    }

    /// Puddle World transitions with `d − 2` extra random coordinates, to exercise the GEMM
    /// path of inputs wider than [`FUSED_MAX_D`].
    fn widened(data: &Transitions, d: usize, seed: u64) -> Transitions {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut widen = |v: &[f32]| -> Vec<f32> {
            v.chunks_exact(2)
                .flat_map(|r| {
                    let extra: Vec<f32> = (2..d).map(|_| rng.random_range(-1.0..1.0)).collect();
                    r.iter().copied().chain(extra)
                })
                .collect()
        };
        Transitions {
            obs_dim: d,
            obs: widen(&data.obs),
            next_obs: widen(&data.next_obs),
            reward: data.reward.clone(),
            terminal: data.terminal.clone(),
        }
    }

    fn f64s(v: &[f32]) -> Vec<f64> {
        v.iter().map(|&x| f64::from(x)).collect()
    }

    /// A random parameter vector (weights and biases uniform in [−1, 1)).
    fn params(g: &Geometry, seed: u64) -> Vec<f32> {
        let mut rng = StdRng::seed_from_u64(seed);
        (0..g.len()).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    /// Gradient BBO's fast-step gradient, eq. 3.27 with eq. 3.7's prior, against a hand
    /// computation in f64 with finite-difference ∇V̂: `Σ_i (2/n)(B̂ψ(s_i) − y_i) ∇B̂ψ(s_i) +
    /// 2λ(ψ − φ0)` with `y_i = r_i + γ(1−d_i) V̂ω(s'_i)`, for the full-vector prior and the
    /// per-tensor-mean one (each tensor's part divided by its size).
    #[test]
    fn gradient_bbo_fast_gradient_matches_a_hand_computation() {
        let data = puddle(64, 1);
        let (psi, omega, phi0) = (params(&G, 2), params(&G, 3), params(&G, 4));
        for form in [PriorForm::FullVector, PriorForm::PerTensorMean] {
            let a = gradient_bbo(UpperStep::Adam, form, 1);
            let rule = rule_of(&a, G);
            let mut w = work_on(&data, &G, StdRng::seed_from_u64(5));
            rule.targets(&omega, &mut w);
            rule.fit_step(&psi, &phi0, 0.3, form, &mut w);
            let (rp, ro) = (Reference::flat(&G, &psi), Reference::flat(&G, &omega));
            let mut want = vec![0.0; G.len()];
            for i in 0..16 {
                let s = f64s(&w.batch.x[2 * i..2 * i + 2]);
                let s2 = f64s(&w.batch.x2[2 * i..2 * i + 2]);
                let y = f64::from(w.batch.r[i]) + 0.9 * f64::from(w.batch.nd[i]) * ro.value(&s2);
                let e = 2.0 / 16.0 * (rp.value(&s) - y);
                for (o, g) in want.iter_mut().zip(rp.grad(&s)) {
                    *o += e * g;
                }
            }
            let sizes = [16, 8, 8, 1];
            let mut k = 0;
            for size in sizes {
                for _ in 0..size {
                    let scale = match form {
                        PriorForm::FullVector => 1.0,
                        PriorForm::PerTensorMean => size as f64,
                    };
                    want[k] += 2.0 * 0.3 * f64::from(psi[k] - phi0[k]) / scale;
                    k += 1;
                }
            }
            let e = rel_err(&f64s(&w.grad), &want);
            assert!(e < 1e-4, "{form:?}: gradient off by {e}");
        }
    }

    /// One training step of gradient BBO by hand: the fast step is Adam's first step on the
    /// fast gradient (each weight moves by `−α g/(|g| + ε)`), then the slow step moves ω by
    /// Adam's first step on `ω − ψ` (`−β sign(ω − ψ)`), or by `β(ψ − ω)` for Polyak.
    #[test]
    fn gradient_bbo_training_step_is_one_adam_fast_step_then_the_slow_step() {
        let data = puddle(64, 1);
        for upper in [UpperStep::Adam, UpperStep::Polyak] {
            let a = gradient_bbo(upper, PriorForm::FullVector, 1);
            let rule = rule_of(&a, G);
            let mut l = rule.init(params(&G, 3));
            l.aux = params(&G, 2); // ψ away from ω and φ0
            let (psi0, omega0) = (l.aux.clone(), l.value.clone());
            // the fast gradient on the step's minibatch, as the previous test checks it
            let mut w = work_on(&data, &G, step_rng(7, 1));
            rule.targets(&omega0, &mut w);
            rule.fit_step(&psi0, &l.phi0, 0.3, PriorForm::FullVector, &mut w);
            let g = w.grad.clone();
            rule.step(&mut l, &mut Work::default(), &data, 7, 1);
            for k in 0..G.len() {
                let want = psi0[k] - 1e-2 * g[k] / (g[k].abs() + 1e-8);
                assert!(
                    (l.aux[k] - want).abs() < 1e-6,
                    "ψ[{k}]: {} vs {want}",
                    l.aux[k]
                );
                let gap = omega0[k] - l.aux[k];
                let want = match upper {
                    UpperStep::Adam => omega0[k] - 0.05 * gap / (gap.abs() + 1e-8),
                    UpperStep::Polyak => omega0[k] - 0.05 * gap,
                };
                assert!(
                    (l.value[k] - want).abs() < 1e-6,
                    "{upper:?} ω[{k}]: {} vs {want}",
                    l.value[k]
                );
            }
        }
    }

    /// 20 states of `data` with made-up values (RMSE only has to be comparable).
    fn eval_set(data: &Transitions) -> EvalSet {
        EvalSet {
            obs_dim: 2,
            obs: data.obs[..40].to_vec(),
            values: (0..20).map(|i| -(i as f64) * 0.1).collect(),
        }
    }

    fn settings(steps: u64, eval_every: u64) -> TrainSettings {
        TrainSettings {
            steps,
            eval_every,
            batch_size: 16,
            gamma: 0.9,
            hidden: 8,
            divergence_factor: 1e6,
        }
    }

    fn batched(
        a: &Algorithm,
        seeds: &[u64],
        data: &[&Transitions],
        state: Option<BatchState>,
        steps: u64,
    ) -> BatchState {
        let d = data[0].obs_dim;
        let g = crate::bbo::train::geometry(a, d, 8);
        let eval = eval_for(d);
        let t = settings(steps, 5);
        let mut st = state.unwrap_or_else(|| BatchState::start(a, &g, &eval, &t, seeds));
        train_batched(
            a,
            &g,
            data,
            &eval,
            &t,
            &mut st,
            None,
            &mut |_, _, _| {},
            &mut |_| Ok(false),
        )
        .unwrap();
        st
    }

    fn eval_for(d: usize) -> EvalSet {
        let base = puddle(40, 99);
        if d == 2 {
            eval_set(&base)
        } else {
            let w = widened(&base, d, 98);
            EvalSet {
                obs_dim: d,
                obs: w.obs[..20 * d].to_vec(),
                values: eval_set(&base).values,
            }
        }
    }

    /// The hand-written passes against burn autodiff: every algorithm trained 12 steps from
    /// the same initial parameters on the same minibatches by the batched trainer and by the
    /// burn learner reaches the same RMSE curve, on 2-D inputs (the fused passes) and 12-D
    /// ones (the GEMM passes).
    #[test]
    fn batched_trainer_matches_the_burn_learners() {
        let device = Device::flex().autodiff();
        let narrow = puddle(200, 11);
        for (data, a) in every_algorithm()
            .into_iter()
            .map(|a| (narrow.clone(), a))
            .chain(
                every_algorithm()
                    .into_iter()
                    .map(|a| (widened(&narrow, 12, 4), a)),
            )
        {
            let st = batched(&a, &[3], &[&data], None, 12);
            let eval = eval_for(data.obs_dim);
            let r = train_network(
                &a,
                &data,
                &eval,
                &settings(12, 5),
                3,
                &device,
                None,
                &mut |_, _| {},
            )
            .unwrap();
            let (got, want) = (&st.runs[0].curve, &r.curve);
            assert_eq!(got.len(), want.len(), "{}", a.name());
            for ((s1, x), (s2, y)) in got.iter().zip(want) {
                assert_eq!(s1, s2);
                assert!(
                    (x - y).abs() < 1e-4 * (1.0 + y.abs()),
                    "{} d={}: step {s1}: rmse {x} vs burn {y}",
                    a.name(),
                    data.obs_dim
                );
            }
            assert_ne!(got[0].1, got.last().unwrap().1, "{} did not move", a.name());
        }
    }

    /// TDC's and GTD2's hand-written θ and w directions equal the burn learner's (autodiff
    /// through the R-operator, itself checked against closed forms in `tdc.rs`) at random θ
    /// and a non-zero w on a tanh net, where the curvature term matters.
    #[test]
    fn gradient_td_directions_match_the_burn_learner() {
        use crate::bbo::tdc::Tdc;
        use crate::bbo::value_net::ValueNet;
        use crate::tensors::matrix;
        let g = Geometry { tanh: true, ..G };
        let device = Device::flex().autodiff();
        let data = puddle(64, 8);
        let (theta, aux) = (params(&g, 12), params(&g, 13));
        for kind in [GradientTd::Tdc, GradientTd::Gtd2] {
            let s = TdcSettings {
                fast_lr: 1e-3,
                slow_lr: 1e-3,
            };
            let a = match kind {
                GradientTd::Tdc => Algorithm::Tdc(s.clone()),
                GradientTd::Gtd2 => Algorithm::Gtd2(s.clone()),
            };
            let rule = rule_of(&a, g);
            let mut w = work_on(&data, &g, StdRng::seed_from_u64(14));
            rule.gradient_td_directions(&theta, &aux, kind, &mut w);
            let mut tdc = Tdc::new(ValueNet::from_flat(&g, &theta, &device), kind, s, 0.9);
            tdc.set_w(&ValueNet::from_flat(&g, &aux, &device).theta());
            let m = |v: &[f32], c| matrix(v.to_vec(), 16, c, &device);
            let b = crate::bbo::Batch {
                obs: m(&w.batch.x, 2),
                act: (),
                reward: m(&w.batch.r, 1),
                next_obs: m(&w.batch.x2, 2),
                not_done: m(&w.batch.nd, 1),
            };
            let (dt, dw, _) = tdc.directions(&b);
            let f = |t: crate::bbo::value_net::Theta| f64s(&t.to_vec());
            let (et, ew) = (
                rel_err(&f64s(&w.grad), &f(dt)),
                rel_err(&f64s(&w.grad2), &f(dw)),
            );
            assert!(et < 1e-4, "{kind:?}: θ direction off by {et}");
            assert!(ew < 1e-4, "{kind:?}: w direction off by {ew}");
        }
    }

    /// The vectorisable `expf` against f64's `exp`, and the tanh built on it at its saturation.
    #[test]
    fn exp_lanes_is_within_two_ulp_and_tanh_saturates_exactly() {
        let ulps = |a: f32, b: f32| (a.to_bits() as i64 - b.to_bits() as i64).abs();
        let mut worst = 0;
        for i in 0..=1_750_000 {
            let x = -87.0 + i as f32 * 1e-4;
            let exact = (x as f64).exp() as f32;
            worst = worst.max(ulps(super::exp_lanes(x), exact));
        }
        assert!(worst <= 2, "exp_lanes is {worst} ulp from e^x on [-87, 88]");
        assert!(super::exp_lanes(f32::NAN).is_nan());
        for x in [
            -1e4f32, -60.0, -43.6, -9.0, -0.5, 0.0, 1e-3, 0.5, 9.0, 43.6, 60.0, 1e4,
        ] {
            let mut z = [x];
            super::sigma(&mut z, true);
            let exact = (x as f64).tanh();
            assert!(
                (z[0] as f64 - exact).abs() <= 3e-7,
                "tanh({x}) = {} not {exact}",
                z[0]
            );
        }
        let mut z = [f32::NAN];
        super::sigma(&mut z, true);
        assert!(
            z[0].is_nan(),
            "a NaN pre-activation must stay NaN (divergence is detected on it)"
        );
    }

    /// A seed trained among others equals, bit for bit, the same seed trained alone; and a
    /// run stopped, written to a checkpoint and read back continues to the same numbers.
    #[test]
    fn seed_batched_equals_seed_alone_and_resume_is_exact() {
        let sets: Vec<Transitions> = (0..3).map(|k| puddle(200, 20 + k)).collect();
        let all: Vec<&Transitions> = sets.iter().collect();
        for a in [
            gradient_bbo(UpperStep::Adam, PriorForm::FullVector, 2),
            Algorithm::Tdc(TdcSettings {
                fast_lr: 2e-3,
                slow_lr: 1e-3,
            }),
        ] {
            let together = batched(&a, &[5, 6, 7], &all, None, 20);
            let alone = batched(&a, &[6], &all[1..2], None, 20);
            let curve = |r: &SeedRun| r.curve.clone();
            assert_eq!(
                curve(&together.runs[1]),
                curve(&alone.runs[0]),
                "{}",
                a.name()
            );
            assert_eq!(together.learners[1].value, alone.learners[0].value);
            // stop at step 10, checkpoint through CBOR, resume to 20
            let half = batched(&a, &[5, 6, 7], &all, None, 10);
            let mut bytes = Vec::new();
            ciborium::into_writer(&half, &mut bytes).unwrap();
            let back: BatchState = ciborium::from_reader(bytes.as_slice()).unwrap();
            let resumed = batched(&a, &[5, 6, 7], &all, Some(back), 20);
            for k in 0..3 {
                assert_eq!(
                    curve(&resumed.runs[k]),
                    curve(&together.runs[k]),
                    "{} seed {k}",
                    a.name()
                );
                assert_eq!(resumed.learners[k].value, together.learners[k].value);
            }
            // seeds differ (their own data and init): the batch is not one seed copied
            assert_ne!(together.learners[0].value, together.learners[1].value);
        }
    }
}
