//! The swish x * sigmoid(x) (ML-Agents' default) and tanh (SB3's and CleanRL's) activations, each
//! as one pass over the values.
//!
//! burn's `silu` is a sigmoid node and a product: Flex evaluates the sigmoid with the scalar
//! libm `expf`, and the autodiff graph recomputes it in the backward pass, so a PPO update spent
//! about a third of its time in `expf` (the issue on learner speed has the profile); its `tanh`
//! calls libm's `tanhf` (and that `expm1f`), half of a Pendulum PPO run's time. Here the value
//! and the derivative are computed together, by an exp written so that the loop vectorises, and
//! the graph holds the linear stand-in `x * d + c` with the constants `d = f'(x)` and
//! `c = f(x) - x * d`: its value is f(x) and its gradient is f'(x), which is all a first-order
//! backward pass asks of it. (The discriminator's gradient penalty differentiates the
//! activation's derivative too; it builds that from burn's own ops, `activation_grad` there.)

use burn::prelude::*;

use crate::tensors::{matrix, values};

const LOG2_E: f32 = std::f32::consts::LOG2_E;
/// ln 2 split so that `n * LN2_HI` is exact for the |n| <= 126 used here (Cody and Waite).
const LN2_HI: f32 = 0.693_145_75;
const LN2_LO: f32 = 1.428_606_8e-6;
/// 1.5 * 2^23: adding and subtracting it rounds an f32 of magnitude below 2^22 to an integer.
const ROUND: f32 = 12_582_912.0;

/// exp(x) for x <= 0 within a few ulp, branch-free and in plain float and integer arithmetic
/// (no saturating casts, no NaN-aware min) so that a loop over it vectorises. Below -87 it
/// returns about exp(-87) (1.6e-38) instead of denormals, and so for NaN, which swish carries
/// on through its factor x.
#[inline(always)]
fn exp_non_positive(x: f32) -> f32 {
    let x = if x > -87.0 { x } else { -87.0 };
    // t holds round(x / ln 2) in its low mantissa bits.
    let t = x * LOG2_E + ROUND;
    let n = t - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    // Taylor series of exp on |r| <= ln(2)/2 to degree 7: truncation error below 1e-8.
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    let k = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    f32::from_bits((k.wrapping_add(127) << 23) as u32) * p
}

/// sigmoid(x) without overflow: from e = exp(-|x|), 1 / (1 + e) above zero and e / (1 + e) below.
#[inline(always)]
pub(crate) fn sigmoid(x: f32) -> f32 {
    let e = exp_non_positive(if x < 0.0 { x } else { -x });
    let s = 1.0 / (1.0 + e);
    if x < 0.0 { e * s } else { s }
}

/// tanh(x) = sign(x) (1 - e) / (1 + e) with e = exp(-2|x|): no overflow, and within about 1e-7
/// of the exact value (absolute; relative near 0, where 1 - e cancels, that is what it keeps).
#[inline(always)]
pub(crate) fn tanh(x: f32) -> f32 {
    let e = exp_non_positive(if x < 0.0 { 2.0 * x } else { -2.0 * x });
    let t = (1.0 - e) / (1.0 + e);
    // NaN passes through (exp_non_positive maps it to a number), so that non-finite inputs
    // still show in the loss.
    if x.is_nan() {
        x
    } else if x < 0.0 {
        -t
    } else {
        t
    }
}

/// Which function a pass computes.
#[derive(Clone, Copy)]
enum Shape {
    Swish,
    Tanh,
}

/// Value and derivative of the activation at `v`.
#[inline(always)]
fn value_and_slope(shape: Shape, v: f32) -> (f32, f32) {
    match shape {
        Shape::Swish => {
            let s = sigmoid(v);
            (v * s, s + v * s * (1.0 - s))
        }
        Shape::Tanh => {
            let t = tanh(v);
            (t, 1.0 - t * t)
        }
    }
}

/// Swish of `x`, differentiable once.
pub fn swish(x: Tensor<2>) -> Tensor<2> {
    activate(Shape::Swish, x)
}

/// tanh of `x`, differentiable once.
pub fn tanh_once(x: Tensor<2>) -> Tensor<2> {
    activate(Shape::Tanh, x)
}

fn activate(shape: Shape, x: Tensor<2>) -> Tensor<2> {
    let [rows, cols] = x.dims();
    let device = x.device();
    let xs = values(x.clone());
    if !x.is_tracked() {
        let mut y = vec![0.0f32; xs.len()];
        values_into(shape, &xs, &mut y);
        return matrix(y, rows, cols, &device);
    }
    let (mut d, mut c) = (vec![0.0f32; xs.len()], vec![0.0f32; xs.len()]);
    slopes_into(shape, &xs, &mut d, &mut c);
    x * matrix(d, rows, cols, &device) + matrix(c, rows, cols, &device)
}

/// `y = f(x)`, 8 lanes wide where the CPU has AVX2 (the same IEEE operations either way, so
/// the same bits: Rust never fuses a multiply and an add on its own).
fn values_into(shape: Shape, xs: &[f32], y: &mut [f32]) {
    #[inline(always)]
    fn body(shape: Shape, xs: &[f32], y: &mut [f32]) {
        match shape {
            Shape::Swish => xs.iter().zip(y).for_each(|(&v, y)| *y = v * sigmoid(v)),
            Shape::Tanh => xs.iter().zip(y).for_each(|(&v, y)| *y = tanh(v)),
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn wide(shape: Shape, xs: &[f32], y: &mut [f32]) {
        body(shape, xs, y)
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { wide(shape, xs, y) };
    }
    body(shape, xs, y)
}

/// The slope `d = f'(x)` and the offset `c = f(x) - x * d` of the linear stand-in, as
/// [`values_into`] vectorised.
fn slopes_into(shape: Shape, xs: &[f32], d: &mut [f32], c: &mut [f32]) {
    #[inline(always)]
    fn body<const SWISH: bool>(xs: &[f32], d: &mut [f32], c: &mut [f32]) {
        let shape = if SWISH { Shape::Swish } else { Shape::Tanh };
        for ((&v, d), c) in xs.iter().zip(d).zip(c) {
            let (y, slope) = value_and_slope(shape, v);
            *d = slope;
            *c = y - v * slope;
        }
    }
    #[inline(always)]
    fn either(shape: Shape, xs: &[f32], d: &mut [f32], c: &mut [f32]) {
        match shape {
            Shape::Swish => body::<true>(xs, d, c),
            Shape::Tanh => body::<false>(xs, d, c),
        }
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn wide(shape: Shape, xs: &[f32], d: &mut [f32], c: &mut [f32]) {
        either(shape, xs, d, c)
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { wide(shape, xs, d, c) };
    }
    either(shape, xs, d, c)
}

/// The implementations [`pass_seconds`] times.
#[derive(Debug, Clone, Copy)]
pub enum Kernel {
    /// burn's `silu`.
    Burn,
    /// [`swish`].
    Mag,
}

/// Seconds per forward and backward pass of swish on one hidden layer's pre-activation of a
/// minibatch, `[64, 128]`, an inner node of an autodiff graph, over `passes` passes
/// (`mag bench learner`).
pub fn pass_seconds(kernel: Kernel, passes: u32) -> f64 {
    let device = Device::flex().autodiff();
    let xs: Vec<f32> = (0..64 * 128).map(|i| ((i * 31 % 97) as f32 - 48.0) * 0.08).collect();
    let leaf = matrix(xs, 64, 128, &device).require_grad();
    let t0 = std::time::Instant::now();
    for _ in 0..passes {
        let x = leaf.clone().mul_scalar(1.0);
        let y = match kernel {
            Kernel::Burn => burn::tensor::activation::silu(x),
            Kernel::Mag => swish(x),
        };
        let grads = y.sum().backward();
        std::hint::black_box(leaf.grad(&grads));
    }
    t0.elapsed().as_secs_f64() / f64::from(passes.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::activation;

    #[test]
    fn the_vectorised_exp_and_sigmoid_agree_with_libm_to_a_few_ulp() {
        let mut worst_exp = 0.0f32;
        let mut worst_sig = 0.0f32;
        for i in 0..=200_000 {
            let x = -87.0 + 87.0 * i as f32 / 200_000.0;
            worst_exp = worst_exp.max((exp_non_positive(x) - x.exp()).abs() / x.exp());
            for x in [x * 0.25, -x * 0.25] {
                let exact = 1.0 / (1.0 + (-f64::from(x)).exp());
                worst_sig = worst_sig.max(((f64::from(sigmoid(x)) - exact).abs() / exact) as f32);
            }
        }
        assert!(worst_exp < 5e-7, "exp relative error {worst_exp}");
        assert!(worst_sig < 5e-7, "sigmoid relative error {worst_sig}");
        assert_eq!(sigmoid(200.0), 1.0);
        assert!(sigmoid(-200.0) < 1e-37);
    }

    /// Values and input gradients of `f` on a fixed `[64, 8]` input, taken through an inner node of
    /// the graph, as in a network, not only from a leaf.
    fn through_the_graph(f: &dyn Fn(Tensor<2>) -> Tensor<2>) -> (Vec<f32>, Vec<f32>) {
        let device = Device::flex().autodiff();
        let weights: Vec<f32> = (0..64 * 8).map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.3).collect();
        let x = matrix(inputs(), 64, 8, &device).require_grad();
        let y = f(x.clone().mul_scalar(0.5));
        let grads = (y.clone() * matrix(weights, 64, 8, &device)).sum().backward();
        (values(y), values(x.grad(&grads).expect("x has a gradient")))
    }

    fn inputs() -> Vec<f32> {
        (0..64 * 8).map(|i| (i as f32 - 256.0) * 0.07).collect()
    }

    /// `f` on the inner node's values with no graph to record.
    fn untracked(f: &dyn Fn(Tensor<2>) -> Tensor<2>) -> Vec<f32> {
        let half: Vec<f32> = inputs().iter().map(|v| v * 0.5).collect();
        values(f(matrix(half, 64, 8, &Device::flex())))
    }

    fn worst(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max)
    }

    /// Asserts that `ours` gives `reference`'s values and gradients, tracked or not, within 2e-6.
    fn assert_matches_burn(
        ours: &dyn Fn(Tensor<2>) -> Tensor<2>,
        reference: &dyn Fn(Tensor<2>) -> Tensor<2>,
    ) {
        let (y, g) = through_the_graph(ours);
        let (y_ref, g_ref) = through_the_graph(reference);
        assert!(worst(&y, &y_ref) < 2e-6, "value {}", worst(&y, &y_ref));
        assert!(worst(&g, &g_ref) < 2e-6, "gradient {}", worst(&g, &g_ref));
        let plain = untracked(ours);
        assert!(worst(&plain, &y) < 2e-6, "untracked against tracked {}", worst(&plain, &y));
    }

    #[test]
    fn tanh_and_its_gradient_match_burns_tanh() {
        assert_matches_burn(&tanh_once, &|x| x.tanh());
        for (x, want) in [(0.0f32, 0.0f32), (30.0, 1.0), (-30.0, -1.0), (1e-3, 1e-3)] {
            assert!((tanh(x) - want).abs() < 1e-7, "tanh({x}) = {}", tanh(x));
        }
        assert!(tanh(f32::NAN).is_nan());
    }

    #[test]
    fn swish_and_its_gradient_match_burns_silu() {
        // The stand-in x * d + c rounds differently from x * s by an ulp or so, hence 2e-6.
        assert_matches_burn(&swish, &|x| activation::silu(x));
        let nan = values(swish(matrix(vec![f32::NAN, 1.0], 1, 2, &Device::flex())));
        assert!(nan[0].is_nan() && (nan[1] - 0.731_058_6).abs() < 1e-6, "{nan:?}");
    }
}
