//! The seeded PRNG, the action heads, and `act`, `seed`, `set_goal_achievement`.
//!
//! The floor is computed from the global `g` at every call, the way training derives it
//! from the moving average: sigma_LB = sigma0 (1 - g) (eq. 2) for continuous heads,
//! delta_z,LB = (delta_z1 - delta_z0) g + delta_z0 (eq. 5) for smoothed categoricals.

use wasm_encoder::{BlockType, Function, InstructionSink, ValType};

use super::math::Math;
use super::{f32c, mem, mlp, Builder, Layout};
use crate::abi;
use crate::model::{Head, PolicyModel, Smoothing};

/// The PRNG state before the host calls `seed`.
pub const DEFAULT_SEED: i64 = 0x2545_f491_4f6c_dd1d;

/// Function indices of the random number routines.
pub struct Prng {
    /// () -> f64, uniform in [0, 1) (53 bits)
    pub uniform64: u32,
    /// () -> f32, standard normal
    pub normal: u32,
}

impl Prng {
    pub fn declare(b: &mut Builder, state: u32, math: &Math) -> Self {
        let f = [ValType::F32];
        // 24 bits are plenty for the normal draws; the categorical needs 53.
        let uniform = b.function(None, &[], &f, &uniform_body(state, false));
        let uniform64 = b.function(None, &[], &[ValType::F64], &uniform_body(state, true));
        let normal = b.function(None, &[], &f, &normal_body(uniform, math.ln));
        Self { uniform64, normal }
    }
}

/// SplitMix64 (Steele et al. 2014); the top 24 bits become an f32 in [0, 1), or the top
/// 53 an f64 (`wide`).
fn uniform_body(state: u32, wide: bool) -> Function {
    let mut f = Function::new([(1, ValType::I64)]);
    let s = &mut f.instructions();
    s.global_get(state)
        .i64_const(0x9e37_79b9_7f4a_7c15_u64 as i64)
        .i64_add()
        .global_set(state);
    s.global_get(state).local_set(0);
    for (shift, multiplier) in [(30, 0xbf58_476d_1ce4_e5b9_u64), (27, 0x94d0_49bb_1331_11eb)] {
        s.local_get(0)
            .local_get(0)
            .i64_const(shift)
            .i64_shr_u()
            .i64_xor();
        s.i64_const(multiplier as i64).i64_mul().local_set(0);
    }
    s.local_get(0)
        .local_get(0)
        .i64_const(31)
        .i64_shr_u()
        .i64_xor();
    if wide {
        s.i64_const(11).i64_shr_u().f64_convert_i64_u();
        s.f64_const((1.0 / (1u64 << 53) as f64).into()).f64_mul();
    } else {
        s.i64_const(40).i64_shr_u().f32_convert_i64_u();
        f32c(s, 1.0 / 16_777_216.0);
        s.f32_mul();
    }
    s.end();
    f
}

/// Marsaglia's polar method: (u, v) uniform in the unit disc, u sqrt(-2 ln s / s).
fn normal_body(uniform: u32, ln: u32) -> Function {
    // locals: 0 u, 1 v, 2 s
    let mut f = Function::new([(3, ValType::F32)]);
    let s = &mut f.instructions();
    s.loop_(BlockType::Empty);
    for l in [0, 1] {
        s.call(uniform);
        f32c(s, 2.0);
        s.f32_mul();
        f32c(s, 1.0);
        s.f32_sub().local_set(l);
    }
    s.local_get(0).local_get(0).f32_mul();
    s.local_get(1).local_get(1).f32_mul().f32_add().local_tee(2);
    f32c(s, 1.0);
    s.f32_ge().local_get(2);
    f32c(s, 0.0);
    s.f32_eq().i32_or().br_if(0);
    s.end();
    s.local_get(0);
    f32c(s, -2.0);
    s.local_get(2)
        .call(ln)
        .f32_mul()
        .local_get(2)
        .f32_div()
        .f32_sqrt();
    s.f32_mul().end();
    f
}

/// `seed(i64)` and `set_goal_achievement(f32)`.
pub fn declare_controls(b: &mut Builder, state: u32, g: u32) {
    let mut f = Function::new([]);
    f.instructions().local_get(0).global_set(state).end();
    b.function(Some("seed"), &[ValType::I64], &[], &f);

    // NaN leaves g unchanged; anything else is clamped to [0, 1] as the tracker does.
    let mut f = Function::new([]);
    let s = &mut f.instructions();
    s.local_get(0).local_get(0).f32_eq().if_(BlockType::Empty);
    s.local_get(0);
    f32c(s, 0.0);
    s.f32_max();
    f32c(s, 1.0);
    s.f32_min().global_set(g);
    s.end().end();
    b.function(Some("set_goal_achievement"), &[ValType::F32], &[], &f);
}

// Locals of `act`.
const MODE: u32 = 0;
const I: u32 = 1;
const K: u32 = 2;
const BEST: u32 = 3;
const A: u32 = 4;
const HI: u32 = 5; // best or largest logit
const LO: u32 = 6; // smallest logit
const TAU: u32 = 7;
// f64: the categorical's weight sum, the uniform draw (first a weight), the running sum
const SUM: u32 = 8;
const U: u32 = 9;
const ACC: u32 = 10;

/// Everything `act` needs to reach.
struct Ctx<'a> {
    layout: &'a Layout,
    out: u32,
    math: &'a Math,
    prng: &'a Prng,
    g: u32,
}

/// `act(mode) -> i32`.
pub fn declare_act(
    b: &mut Builder,
    m: &PolicyModel,
    layout: &Layout,
    math: &Math,
    prng: &Prng,
    forward: u32,
    g: u32,
) {
    let mut f = Function::new([(3, ValType::I32), (4, ValType::F32), (3, ValType::F64)]);
    let s = &mut f.instructions();
    s.local_get(MODE)
        .i32_const(1)
        .i32_gt_u()
        .if_(BlockType::Empty);
    s.i32_const(abi::ERR_BAD_MODE).return_().end();
    // x * 0 is 0 for every finite x and NaN for NaN and the infinities.
    s.i32_const(0).local_set(I);
    s.loop_(BlockType::Empty);
    s.local_get(I).f32_load(mem(layout.obs, 2));
    f32c(s, 0.0);
    s.f32_mul();
    f32c(s, 0.0);
    s.f32_ne().if_(BlockType::Empty);
    s.i32_const(abi::ERR_NON_FINITE_OBSERVATION).return_().end();
    s.local_get(I).i32_const(4).i32_add().local_tee(I);
    s.i32_const(4 * m.obs_dim as i32).i32_ne().br_if(0);
    s.end();
    s.call(forward);
    let cx = Ctx {
        layout,
        out: mlp::output(layout, m),
        math,
        prng,
        g,
    };
    for (j, &bounds) in m.action_bounds.iter().enumerate() {
        let j = j as u32;
        match &m.head {
            Head::Gaussian { sigma, sigma0 } => gaussian(s, &cx, j, sigma[j as usize], *sigma0),
            Head::Squashed {
                sigma0,
                log_std_min,
                log_std_max,
            } => squashed(
                s,
                &cx,
                j,
                m.action_dim as u32,
                *sigma0,
                (*log_std_min, *log_std_max),
            ),
            Head::Categorical { bins, smoothing } => {
                categorical(s, &cx, j, *bins as u32, *smoothing)
            }
        }
        store_action(s, cx.layout, j, bounds);
    }
    s.i32_const(0).end();
    b.function(Some("act"), &[ValType::I32], &[ValType::I32], &f);
}

/// Pushes sigma_LB = sigma0 (1 - g).
fn sigma_lb(s: &mut InstructionSink, sigma0: f32, g: u32) {
    f32c(s, sigma0);
    f32c(s, 1.0);
    s.global_get(g).f32_sub().f32_mul();
}

/// PPO: a = mu, or mu + max(sigma, sigma_LB) N(0, 1).
fn gaussian(s: &mut InstructionSink, cx: &Ctx, j: u32, sigma: f32, sigma0: f32) {
    s.i32_const(0).f32_load(mem(cx.out + 4 * j, 2)).local_set(A);
    s.local_get(MODE).if_(BlockType::Empty);
    s.local_get(A);
    f32c(s, sigma);
    add_floored_noise(s, cx, sigma0);
    s.end();
}

/// With [mu, sigma] on the stack: A = mu + max(sigma, sigma_LB) N(0, 1).
fn add_floored_noise(s: &mut InstructionSink, cx: &Ctx, sigma0: f32) {
    sigma_lb(s, sigma0, cx.g);
    s.f32_max()
        .call(cx.prng.normal)
        .f32_mul()
        .f32_add()
        .local_set(A);
}

/// SAC: a = tanh(mu), or tanh(mu + max(e^{clamp(log sigma)}, sigma_LB) N(0, 1)).
fn squashed(
    s: &mut InstructionSink,
    cx: &Ctx,
    j: u32,
    dims: u32,
    sigma0: f32,
    (log_std_min, log_std_max): (f32, f32),
) {
    s.i32_const(0).f32_load(mem(cx.out + 4 * j, 2)).local_set(A);
    s.local_get(MODE).if_(BlockType::Empty);
    s.local_get(A);
    s.i32_const(0).f32_load(mem(cx.out + 4 * (dims + j), 2));
    f32c(s, log_std_max);
    s.f32_min();
    f32c(s, log_std_min);
    s.f32_max().call(cx.math.exp);
    add_floored_noise(s, cx, sigma0);
    s.end();
    s.local_get(A).call(cx.math.tanh).local_set(A);
}

/// Action dimension `j` of `bins` logits: the most probable bin, or a sample from
/// softmax(z / tau) with tau = max(1, range z) / |delta_z,LB| (algorithm 3; tau = 1 without
/// smoothing). A = the bin's value in [-1, 1].
fn categorical(s: &mut InstructionSink, cx: &Ctx, j: u32, bins: u32, smoothing: Option<Smoothing>) {
    let base = cx.out + 4 * j * bins;
    let load_k = |s: &mut InstructionSink| {
        s.local_get(K).i32_const(2).i32_shl().f32_load(mem(base, 2));
    };
    // k = 1 .. bins over `body`
    let each_k = |s: &mut InstructionSink, from: i32, body: &dyn Fn(&mut InstructionSink)| {
        s.i32_const(from).local_set(K);
        s.loop_(BlockType::Empty);
        body(s);
        s.local_get(K).i32_const(1).i32_add().local_tee(K);
        s.i32_const(bins as i32).i32_ne().br_if(0);
        s.end();
    };
    s.i32_const(0).local_set(BEST);
    s.i32_const(0)
        .f32_load(mem(base, 2))
        .local_tee(HI)
        .local_set(LO);
    s.local_get(MODE).if_(BlockType::Empty);
    {
        each_k(s, 1, &|s| {
            load_k(s);
            s.local_get(HI).f32_max().local_set(HI);
            load_k(s);
            s.local_get(LO).f32_min().local_set(LO);
        });
        match smoothing {
            Some(sm) => {
                f32c(s, 1.0);
                s.local_get(HI).local_get(LO).f32_sub().f32_max();
                f32c(s, sm.delta_z1 - sm.delta_z0);
                s.global_get(cx.g).f32_mul();
                f32c(s, sm.delta_z0);
                s.f32_add().f32_abs().f32_div().local_set(TAU);
            }
            None => {
                f32c(s, 1.0);
                s.local_set(TAU);
            }
        }
        // The weights are summed and searched in f64 with a 53-bit uniform, as the engine
        // samples: in f32 a bin at the floor at high g (e^-15 of a sum near 10) would
        // vanish below the sum's rounding and never be drawn.
        s.f64_const(0.0.into()).local_set(SUM);
        each_k(s, 0, &|s| {
            s.local_get(K).i32_const(3).i32_shl();
            load_k(s);
            s.local_get(HI)
                .f32_sub()
                .local_get(TAU)
                .f32_div()
                .call(cx.math.exp)
                .f64_promote_f32();
            s.local_tee(U).f64_store(mem(cx.layout.probs, 3));
            s.local_get(SUM).local_get(U).f64_add().local_set(SUM);
        });
        s.call(cx.prng.uniform64)
            .local_get(SUM)
            .f64_mul()
            .local_set(U);
        s.f64_const(0.0.into()).local_set(ACC);
        s.i32_const(bins as i32 - 1).local_set(BEST);
        s.block(BlockType::Empty);
        each_k(s, 0, &|s| {
            s.local_get(ACC);
            s.local_get(K).i32_const(3).i32_shl();
            s.f64_load(mem(cx.layout.probs, 3)).f64_add().local_set(ACC);
            s.local_get(U).local_get(ACC).f64_lt().if_(BlockType::Empty);
            s.local_get(K).local_set(BEST).br(2); // out of if, loop, block
            s.end();
        });
        s.end();
    }
    s.else_();
    // The first of equal maxima, as the engine's argmax.
    each_k(s, 1, &|s| {
        load_k(s);
        s.local_get(HI).f32_gt().if_(BlockType::Empty);
        load_k(s);
        s.local_set(HI).local_get(K).local_set(BEST);
        s.end();
    });
    s.end();
    // -1 + 2 k / (bins - 1)
    f32c(s, -1.0);
    f32c(s, 2.0);
    s.local_get(BEST).f32_convert_i32_s().f32_mul();
    f32c(s, bins as f32 - 1.0);
    s.f32_div().f32_add().local_set(A);
}

/// action[j] = lo + (clamp(A, -1, 1) + 1) / 2 (hi - lo), the engine's mapping to task units.
fn store_action(s: &mut InstructionSink, layout: &Layout, j: u32, (lo, hi): (f32, f32)) {
    s.i32_const(0).local_get(A);
    f32c(s, 1.0);
    s.f32_min();
    f32c(s, -1.0);
    s.f32_max();
    f32c(s, 1.0);
    s.f32_add();
    f32c(s, 0.5);
    s.f32_mul();
    f32c(s, hi - lo);
    s.f32_mul();
    f32c(s, lo);
    s.f32_add().f32_store(mem(layout.action + 4 * j, 2));
}
