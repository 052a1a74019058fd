//! The activations and the two element-wise passes of a layer: after its matrix product,
//! the bias add and the activation in one pass; in the backward pass, the activation's
//! derivative and the bias gradient in one pass.
//!
//! The functions are written for vectorization (see `simd`): ELU and tanh go through
//! [`expm1`], a polynomial e^x - 1 within 2e-7 relative error that keeps its accuracy
//! near 0 and saturates without overflow.

use serde::{Deserialize, Serialize};

use super::simd::vectorized;

/// The activation between the layers of an MLP (none after the last).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    #[default]
    Elu,
    Relu,
    Tanh,
}

/// 1 / ln 2
const LOG2_E: f32 = std::f32::consts::LOG2_E;
/// ln 2 = LN2_HI + LN2_LO, LN2_HI with 9 significant bits so that n LN2_HI is exact for
/// |n| < 2^15 (Cody and Waite's split).
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
/// 1.5 2^23: adding it rounds a float of magnitude below 2^22 to an integer, which then
/// sits in the low bits of the sum's mantissa.
const ROUND: f32 = 12_582_912.0;
/// The range of x for which 2^round(x / ln 2) is a normal float (exponent -126 to 127).
const EXP_MIN_X: f32 = -87.0;
const EXP_MAX_X: f32 = 88.0;

/// e^x - 1, within 2e-7 relative error for x in [-87, 88]; below -87 it is -1 (the
/// exact value rounds to -1 there), above 88 it stays at e^88 - 1. NaN gives NaN.
#[inline(always)]
pub fn expm1(x: f32) -> f32 {
    // (clamp passes NaN through)
    let x = x.clamp(EXP_MIN_X, EXP_MAX_X);
    // x = n ln 2 + r with n = round(x / ln 2), |r| <= ln(2) / 2.
    let shifted = x * LOG2_E + ROUND;
    let n = shifted - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    // e^r - 1 by its Taylor series to r^7: the next term is below 2e-8 of r here.
    let q = 1.0 / 2.0
        + r * (1.0 / 6.0
            + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))));
    let p = r + r * r * q;
    // 2^n from the bits: n + 127 in the exponent field. The low bits of `shifted` minus
    // those of ROUND are n in two's complement (integer ops, so the loop stays vectorized).
    let n_bits = shifted.to_bits().wrapping_sub(ROUND.to_bits());
    let two_n = f32::from_bits(n_bits.wrapping_add(127) << 23);
    // e^x - 1 = 2^n (e^r - 1) + (2^n - 1); 2^n - 1 is exact for |n| <= 24, and for larger
    // n the first term is below its rounding error.
    two_n * p + (two_n - 1.0)
}

/// ELU with alpha 1: x for x > 0, e^x - 1 otherwise.
#[inline(always)]
pub fn elu(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        expm1(x)
    }
}

/// tanh x = (1 - e^-2|x|) / (1 + e^-2|x|) with the sign of x. Through e^-2|x| - 1 it is
/// accurate near 0 and saturates at +-1 for large |x| without overflow.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    let e = expm1(-2.0 * x.abs());
    (-e / (e + 2.0)).copysign(x)
}

/// max(x, 0), with NaN passed through.
#[inline(always)]
pub fn relu(x: f32) -> f32 {
    if x < 0.0 {
        0.0
    } else {
        x
    }
}

/// The derivatives from the activation's output y = f(x), which is what the forward pass
/// keeps. ELU: 1 for x > 0, e^x = y + 1 otherwise.
#[inline(always)]
fn elu_derivative(y: f32) -> f32 {
    if y > 0.0 {
        1.0
    } else {
        y + 1.0
    }
}

/// tanh' = 1 - tanh^2.
#[inline(always)]
fn tanh_derivative(y: f32) -> f32 {
    1.0 - y * y
}

/// ReLU: 1 for x > 0, else 0 (torch's choice at 0).
#[inline(always)]
fn relu_derivative(y: f32) -> f32 {
    if y > 0.0 {
        1.0
    } else {
        0.0
    }
}

/// z <- f(z + b) on each row of `z` (`[rows, bias.len()]`), the pass after a layer's
/// matrix product; `None` is the identity, for the output layer.
pub(super) fn bias_activation(z: &mut [f32], bias: &[f32], activation: Option<Activation>) {
    match activation {
        None => vectorized(|| map_rows(z, bias, |x| x)),
        Some(Activation::Elu) => vectorized(|| map_rows(z, bias, elu)),
        Some(Activation::Relu) => vectorized(|| map_rows(z, bias, relu)),
        Some(Activation::Tanh) => vectorized(|| map_rows(z, bias, tanh)),
    }
}

#[inline(always)]
fn map_rows(z: &mut [f32], bias: &[f32], f: impl Fn(f32) -> f32) {
    for row in z.chunks_exact_mut(bias.len()) {
        for (z, &b) in row.iter_mut().zip(bias) {
            *z = f(*z + b);
        }
    }
}

/// The backward pass through a layer's activation: `delta` holds dL/dy for the layer's
/// output `y` and becomes dL/dz = dL/dy f'(z), with f' read from y; `bias_grad`, when
/// given, becomes dL/db, the column sums of dL/dz (rows in order). `None` is the identity,
/// whose `y` is not read.
pub(super) fn activation_backward(
    delta: &mut [f32],
    y: &[f32],
    activation: Option<Activation>,
    bias_grad: Option<&mut [f32]>,
) {
    match activation {
        None => {
            if let Some(db) = bias_grad {
                vectorized(|| column_sums(delta, db));
            }
        }
        Some(Activation::Elu) => vectorized(|| chain_rows(delta, y, bias_grad, elu_derivative)),
        Some(Activation::Relu) => vectorized(|| chain_rows(delta, y, bias_grad, relu_derivative)),
        Some(Activation::Tanh) => vectorized(|| chain_rows(delta, y, bias_grad, tanh_derivative)),
    }
}

#[inline(always)]
fn column_sums(m: &[f32], sums: &mut [f32]) {
    sums.fill(0.0);
    for row in m.chunks_exact(sums.len()) {
        for (s, &x) in sums.iter_mut().zip(row) {
            *s += x;
        }
    }
}

#[inline(always)]
fn chain_rows(
    delta: &mut [f32],
    y: &[f32],
    bias_grad: Option<&mut [f32]>,
    derivative: impl Fn(f32) -> f32,
) {
    match bias_grad {
        Some(db) => {
            db.fill(0.0);
            let width = db.len();
            for (d_row, y_row) in delta.chunks_exact_mut(width).zip(y.chunks_exact(width)) {
                for ((d, &y), s) in d_row.iter_mut().zip(y_row).zip(db.iter_mut()) {
                    *d *= derivative(y);
                    *s += *d;
                }
            }
        }
        None => {
            for (d, &y) in delta.iter_mut().zip(y) {
                *d *= derivative(y);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Inputs over the whole float range of interest: a dense grid, saturation, tiny and
    /// subnormal values, signed zeros.
    fn inputs() -> Vec<f32> {
        let mut xs: Vec<f32> = (-20_000..=20_000).map(|i| i as f32 * 0.0045).collect();
        for e in -45..=1 {
            let x = 10f32.powi(e);
            xs.extend([x, -x, 3.7 * x, -3.7 * x]);
        }
        xs.extend([
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            1e-40,
            -1e-40,
            f32::from_bits(1),
            -f32::from_bits(1),
            0.0,
            -0.0,
            -86.9,
            -87.5,
            -100.0,
            -1e30,
            -f32::MAX,
            50.0,
            1e30,
            f32::MAX,
        ]);
        xs
    }

    /// |got - want| / |want|, 0 when both are 0.
    fn relative(got: f32, want: f64) -> f64 {
        if want == 0.0 {
            (got as f64).abs()
        } else {
            ((got as f64 - want) / want).abs()
        }
    }

    /// The worst relative error of `f` (run through a layer's forward pass) against `want`.
    fn worst(activation: Activation, want: impl Fn(f64) -> f64) -> (f64, f32) {
        let xs = inputs();
        let mut ys = xs.clone();
        bias_activation(&mut ys, &[0.0], Some(activation));
        xs.iter()
            .zip(&ys)
            .map(|(&x, &y)| (relative(y, want(x as f64)), x))
            .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a })
    }

    #[test]
    fn expm1_is_within_2e7_relative_of_f64() {
        for x in inputs().into_iter().filter(|&x| x <= EXP_MAX_X) {
            let err = relative(expm1(x), (x as f64).exp_m1());
            assert!(
                err < 2e-7,
                "expm1({x:e}) = {:e}: relative error {err:e}",
                expm1(x)
            );
        }
        assert!(expm1(f32::NAN).is_nan());
        assert_eq!(expm1(-1e30), -1.0);
    }

    #[test]
    fn elu_is_within_2e7_relative_of_f64_and_saturates_at_minus_one() {
        let elu64 = |x: f64| if x > 0.0 { x } else { x.exp_m1() };
        let (err, at) = worst(Activation::Elu, elu64);
        assert!(err < 2e-7, "ELU: relative error {err:e} at {at:e}");
        let mut y = [-1e30, -100.0, f32::MAX, -1e-40, f32::NAN];
        bias_activation(&mut y, &[0.0], Some(Activation::Elu));
        assert_eq!(&y[..4], &[-1.0, -1.0, f32::MAX, -1e-40]);
        assert!(y[4].is_nan());
    }

    #[test]
    fn tanh_is_within_3e7_relative_of_f64_and_saturates_at_one() {
        let (err, at) = worst(Activation::Tanh, f64::tanh);
        assert!(err < 3e-7, "tanh: relative error {err:e} at {at:e}");
        let mut y = [10.0, -10.0, 1e30, -f32::MAX, 1e-40, -1e-40, f32::NAN];
        bias_activation(&mut y, &[0.0], Some(Activation::Tanh));
        assert_eq!(&y[..6], &[1.0, -1.0, 1.0, -1.0, 1e-40, -1e-40]);
        assert!(y[6].is_nan());
    }

    #[test]
    fn relu_is_exact_and_passes_nan() {
        let (err, at) = worst(Activation::Relu, |x| x.max(0.0));
        assert_eq!(err, 0.0, "ReLU differs at {at:e}");
        let mut y = [f32::NAN];
        bias_activation(&mut y, &[0.0], Some(Activation::Relu));
        assert!(y[0].is_nan());
    }

    #[test]
    fn the_bias_is_added_per_column_before_the_activation() {
        let mut z = [0.5, -0.5, 1.5, -2.0];
        bias_activation(&mut z, &[1.0, -1.0], Some(Activation::Relu));
        assert_eq!(z, [1.5, 0.0, 2.5, 0.0]);
        let mut z = [0.5, -0.5, 1.5, -2.0];
        bias_activation(&mut z, &[1.0, -1.0], None);
        assert_eq!(z, [1.5, -1.5, 2.5, -3.0]);
    }

    #[test]
    fn derivatives_from_the_output_match_f64_and_sum_into_the_bias_gradient() {
        // Rows of 3: x, and an upstream gradient per element.
        let x: Vec<f32> = (0..300).map(|i| (i as f32 - 150.0) * 0.037).collect();
        let upstream: Vec<f32> = (0..300).map(|i| 1.0 + (i % 7) as f32 * 0.25).collect();
        type Derivative = fn(f64) -> f64;
        let cases: [(Activation, Derivative); 3] = [
            (Activation::Elu, |x| if x > 0.0 { 1.0 } else { x.exp() }),
            (Activation::Tanh, |x| 1.0 - x.tanh().powi(2)),
            (Activation::Relu, |x| if x > 0.0 { 1.0 } else { 0.0 }),
        ];
        for (activation, derivative) in cases {
            let mut y = x.clone();
            bias_activation(&mut y, &[0.0; 3], Some(activation));
            let mut delta = upstream.clone();
            let mut db = [f32::NAN; 3];
            activation_backward(&mut delta, &y, Some(activation), Some(&mut db));
            let mut sums = [0.0f64; 3];
            for (i, (&x, &g)) in x.iter().zip(&upstream).enumerate() {
                let want = g as f64 * derivative(x as f64);
                assert!(
                    (delta[i] as f64 - want).abs() < 3e-7 * g as f64,
                    "{activation:?}'({x}) * {g}: {} vs {want}",
                    delta[i]
                );
                sums[i % 3] += want;
            }
            for (s, want) in db.iter().zip(sums) {
                assert!((*s as f64 - want).abs() < 1e-5 * want.abs().max(1.0));
            }
        }
    }
}
