//! exp, tanh and ln for a machine that has none: range reduction and polynomials, the
//! coefficients of Cephes' single-precision `expf`, `tanhf` and `logf` (S. Moshier),
//! which are accurate to about one ulp. exp and tanh work on four lanes at once (the
//! dense kernel's activations) and have one-lane wrappers; ln is only needed one value
//! at a time (the sampler).

use wasm_encoder::{BlockType, Function, ValType};

use super::{f32c, v128_splat_f32, v128_splat_i32, Builder};

/// Function indices of the math routines in a module.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Math {
    /// (v128) -> v128, e^x per lane.
    pub exp4: u32,
    /// (v128) -> v128, tanh x per lane.
    pub tanh4: u32,
    /// (f32) -> f32
    pub exp: u32,
    /// (f32) -> f32
    pub tanh: u32,
    /// (f32) -> f32, natural logarithm.
    pub ln: u32,
}

const LOG2E: f32 = std::f32::consts::LOG2_E;
/// ln 2 split in two (C1 exact in few bits) so that x - n ln 2 loses nothing.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
// Cephes' published digits, kept so they can be checked against the source.
#[allow(clippy::excessive_precision)]
const EXP_POLY: [f32; 6] = [
    1.987_569_1e-4,
    1.398_199_9e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    1.666_666_5e-1,
    5.000_000_1e-1,
];
// Cephes' published digits, kept so they can be checked against the source.
#[allow(clippy::excessive_precision)]
const TANH_POLY: [f32; 5] = [
    -5.704_988_7e-3,
    2.063_908_9e-2,
    -5.373_971_6e-2,
    1.333_144_2e-1,
    -3.333_328_2e-1,
];
// Cephes' published digits, kept so they can be checked against the source.
#[allow(clippy::excessive_precision)]
const LN_POLY: [f32; 9] = [
    7.037_683_6e-2,
    -1.151_461e-1,
    1.167_699_9e-1,
    -1.242_014_1e-1,
    1.424_932_3e-1,
    -1.666_805_8e-1,
    2.000_071_4e-1,
    -2.499_999_4e-1,
    3.333_333_1e-1,
];
const SQRT_HALF: f32 = std::f32::consts::FRAC_1_SQRT_2;

impl Math {
    /// Adds the routines to `b`. With `export`, the one-lane versions are exported as
    /// `exp`, `tanh` and `ln` (the accuracy tests use that).
    pub(crate) fn declare(b: &mut Builder, export: bool) -> Self {
        let name = |n: &'static str| export.then_some(n);
        let v = [ValType::V128];
        let f = [ValType::F32];
        let exp4 = b.function(None, &v, &v, &exp4_body());
        let tanh4 = b.function(None, &v, &v, &tanh4_body(exp4));
        let exp = b.function(name("exp"), &f, &f, &one_lane(exp4));
        let tanh = b.function(name("tanh"), &f, &f, &one_lane(tanh4));
        let ln = b.function(name("ln"), &f, &f, &ln_body());
        Self {
            exp4,
            tanh4,
            exp,
            tanh,
            ln,
        }
    }
}

/// Horner's scheme over the v128 in local `x`, leaving the polynomial on the stack.
fn horner4(s: &mut wasm_encoder::InstructionSink, x: u32, coefficients: &[f32]) {
    v128_splat_f32(s, coefficients[0]);
    for &c in &coefficients[1..] {
        s.local_get(x).f32x4_mul();
        v128_splat_f32(s, c);
        s.f32x4_add();
    }
}

/// e^x = 2^n e^r with n = round(x log2 e), r = x - n ln 2 in [-ln2/2, ln2/2];
/// e^r = 1 + r + r^2 P(r). 2^n is applied in two halves so that results in the subnormal
/// range and up to the overflow threshold come out right with a single rounding.
fn exp4_body() -> Function {
    // locals: 0 x (param), 1 n (float), 2 r, 3 y, 4 n (integer)
    let mut f = Function::new([(4, ValType::V128)]);
    let s = &mut f.instructions();
    // x = clamp(x, -104, 88.8): beyond these e^x is 0 or inf in f32 anyway.
    s.local_get(0);
    v128_splat_f32(s, 88.8);
    s.f32x4_min();
    v128_splat_f32(s, -104.0);
    s.f32x4_max().local_set(0);
    s.local_get(0);
    v128_splat_f32(s, LOG2E);
    s.f32x4_mul().f32x4_nearest().local_set(1);
    // r = (x - n C1) - n C2
    s.local_get(0).local_get(1);
    v128_splat_f32(s, LN2_HI);
    s.f32x4_mul().f32x4_sub().local_get(1);
    v128_splat_f32(s, LN2_LO);
    s.f32x4_mul().f32x4_sub().local_set(2);
    // y = P(r) r^2 + r + 1
    horner4(s, 2, &EXP_POLY);
    s.local_get(2).local_get(2).f32x4_mul().f32x4_mul();
    s.local_get(2).f32x4_add();
    v128_splat_f32(s, 1.0);
    s.f32x4_add().local_set(3);
    // n1 = n >> 1, n2 = n - n1; y * 2^n1 * 2^n2
    s.local_get(1).i32x4_trunc_sat_f32x4_s().local_set(4);
    s.local_get(3);
    s.local_get(4).i32_const(1).i32x4_shr_s();
    v128_splat_i32(s, 127);
    s.i32x4_add().i32_const(23).i32x4_shl().f32x4_mul();
    s.local_get(4)
        .local_get(4)
        .i32_const(1)
        .i32x4_shr_s()
        .i32x4_sub();
    v128_splat_i32(s, 127);
    s.i32x4_add().i32_const(23).i32x4_shl().f32x4_mul();
    s.end();
    f
}

/// tanh x: x + x^3 P(x^2) for |x| < 0.625, else sign(x) (1 - 2 / (e^{2|x|} + 1)).
fn tanh4_body(exp4: u32) -> Function {
    // locals: 0 x (param), 1 z = x^2, 2 small result, 3 large result
    let mut f = Function::new([(3, ValType::V128)]);
    let s = &mut f.instructions();
    s.local_get(0).local_get(0).f32x4_mul().local_set(1);
    horner4(s, 1, &TANH_POLY);
    s.local_get(1).f32x4_mul().local_get(0).f32x4_mul();
    s.local_get(0).f32x4_add().local_set(2);
    v128_splat_f32(s, 1.0);
    v128_splat_f32(s, 2.0);
    s.local_get(0).f32x4_abs();
    v128_splat_f32(s, 2.0);
    s.f32x4_mul().call(exp4);
    v128_splat_f32(s, 1.0);
    s.f32x4_add().f32x4_div().f32x4_sub();
    // copy the sign of x
    s.local_get(0);
    v128_splat_i32(s, i32::MIN);
    s.v128_and().v128_or().local_set(3);
    // choose per lane
    s.local_get(2).local_get(3).local_get(0).f32x4_abs();
    v128_splat_f32(s, 0.625);
    s.f32x4_lt().v128_bitselect();
    s.end();
    f
}

/// A one-lane wrapper around a four-lane routine.
fn one_lane(four: u32) -> Function {
    let mut f = Function::new([]);
    f.instructions()
        .local_get(0)
        .f32x4_splat()
        .call(four)
        .f32x4_extract_lane(0)
        .end();
    f
}

/// ln x = ln m + e ln 2 with x = m 2^e, m in [sqrt(1/2), sqrt 2); ln(1 + t) as
/// t - t^2/2 + t^3 P(t).
fn ln_body() -> Function {
    // locals: 0 x (param), 1 e (f32), 2 t, 3 z = t^2, 4 y, 5 bits (i32), 6 e (i32)
    let mut f = Function::new([(4, ValType::F32), (2, ValType::I32)]);
    let s = &mut f.instructions();
    // NaN and negative -> NaN; 0 -> -inf; +inf -> +inf.
    s.local_get(0).local_get(0).f32_ne().local_get(0);
    f32c(s, 0.0);
    s.f32_lt().i32_or().if_(BlockType::Empty);
    f32c(s, f32::NAN);
    s.return_().end();
    s.local_get(0);
    f32c(s, 0.0);
    s.f32_eq().if_(BlockType::Empty);
    f32c(s, f32::NEG_INFINITY);
    s.return_().end();
    s.local_get(0);
    f32c(s, f32::INFINITY);
    s.f32_eq().if_(BlockType::Empty);
    f32c(s, f32::INFINITY);
    s.return_().end();
    // Subnormals: scale into the normal range first.
    s.i32_const(-126).local_set(6);
    s.local_get(0);
    f32c(s, f32::MIN_POSITIVE);
    s.f32_lt().if_(BlockType::Empty);
    s.local_get(0);
    f32c(s, 8_388_608.0); // 2^23
    s.f32_mul().local_set(0);
    s.i32_const(-126 - 23).local_set(6);
    s.end();
    // e = exponent + bias correction, m in [0.5, 1)
    s.local_get(0).i32_reinterpret_f32().local_set(5);
    s.local_get(5)
        .i32_const(23)
        .i32_shr_u()
        .local_get(6)
        .i32_add()
        .local_set(6);
    s.local_get(5)
        .i32_const(0x007f_ffff)
        .i32_and()
        .i32_const(0x3f00_0000)
        .i32_or()
        .f32_reinterpret_i32()
        .local_set(2);
    // m < sqrt(1/2): e -= 1, t = 2m - 1; else t = m - 1
    s.local_get(2);
    f32c(s, SQRT_HALF);
    s.f32_lt().if_(BlockType::Empty);
    s.local_get(6).i32_const(1).i32_sub().local_set(6);
    s.local_get(2).local_get(2).f32_add().local_set(2);
    s.end();
    s.local_get(2);
    f32c(s, 1.0);
    s.f32_sub().local_set(2);
    s.local_get(6).f32_convert_i32_s().local_set(1);
    s.local_get(2).local_get(2).f32_mul().local_set(3);
    // y = t z P(t)
    f32c(s, LN_POLY[0]);
    for &c in &LN_POLY[1..] {
        s.local_get(2).f32_mul();
        f32c(s, c);
        s.f32_add();
    }
    s.local_get(2).f32_mul().local_get(3).f32_mul().local_set(4);
    // y += e C2; y -= z / 2; result = t + y + e C1
    s.local_get(4).local_get(1);
    f32c(s, LN2_LO);
    s.f32_mul().f32_add().local_set(4);
    s.local_get(4).local_get(3);
    f32c(s, 0.5);
    s.f32_mul().f32_sub().local_set(4);
    s.local_get(2).local_get(4).f32_add().local_get(1);
    f32c(s, LN2_HI);
    s.f32_mul().f32_add();
    s.end();
    f
}

/// A module exporting `exp`, `tanh` and `ln` and nothing of a policy: what the accuracy
/// tests run.
pub fn test_module() -> Vec<u8> {
    let mut b = Builder::new();
    Math::declare(&mut b, true);
    b.finish(1, &[], &[])
}
