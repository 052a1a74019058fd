//! The network: observation normalization, then dense layers with an f32x4 kernel.
//!
//! Each layer's outputs are computed four at a time (one v128 accumulator per four
//! outputs), up to four accumulators in flight so the additions do not wait on each
//! other. The weights are packed in the order the kernel reads them, so one pointer walks
//! forward through a layer: per block of up to 16 outputs, the bias, then for each input
//! the weights of that input to the block's outputs. Outputs are padded to a multiple of
//! four with zero weights; the padding is never read as an input.

use wasm_encoder::{BlockType, Function, InstructionSink, ValType};

use super::math::Math;
use super::{mem, v128_splat_f32, Builder, Layout};
use crate::model::{Activation, Dense, PolicyModel};

/// Accumulators per block: 16 outputs.
const BLOCK: usize = 4;

/// `n` rounded up to a multiple of 4.
pub fn padded(n: usize) -> usize {
    n.div_ceil(4) * 4
}

/// Groups of four outputs per block, in the order the kernel visits them.
fn blocks(outputs: usize) -> Vec<usize> {
    let groups = padded(outputs) / 4;
    let mut b = vec![BLOCK; groups / BLOCK];
    if !groups.is_multiple_of(BLOCK) {
        b.push(groups % BLOCK);
    }
    b
}

/// The layer's weights and biases in kernel order.
pub fn pack(layer: &Dense) -> Vec<f32> {
    let w = |o: usize, i: usize| {
        if o < layer.outputs {
            layer.weight[o * layer.inputs + i]
        } else {
            0.0
        }
    };
    let mut out = Vec::new();
    let mut first = 0;
    for groups in blocks(layer.outputs) {
        let outs = first..first + 4 * groups;
        out.extend(
            outs.clone()
                .map(|o| layer.bias.get(o).copied().unwrap_or(0.0)),
        );
        for i in 0..layer.inputs {
            out.extend(outs.clone().map(|o| w(o, i)));
        }
        first += 4 * groups;
    }
    out
}

/// Where the last layer leaves the network's output.
pub fn output(layout: &Layout, model: &PolicyModel) -> u32 {
    layout.buf[model.layers.len() % 2]
}

// Locals of the forward function.
const IPTR: u32 = 0;
const WPTR: u32 = 1;
const OPTR: u32 = 2;
const COUNT: u32 = 3;
const ACC: u32 = 4; // ACC .. ACC + BLOCK
const X: u32 = ACC + BLOCK as u32;

/// Declares `forward() -> ()`: observations at `layout.obs` to outputs at [`output`].
pub fn declare_forward(b: &mut Builder, m: &PolicyModel, layout: &Layout, math: &Math) -> u32 {
    let mut f = Function::new([(4, ValType::I32), (BLOCK as u32 + 1, ValType::V128)]);
    let s = &mut f.instructions();
    let input = match &m.normalization {
        Some(_) => {
            normalize(s, m.obs_dim, layout);
            layout.buf[0]
        }
        None => layout.obs,
    };
    let last = m.layers.len() - 1;
    for (k, layer) in m.layers.iter().enumerate() {
        let from = if k == 0 { input } else { layout.buf[k % 2] };
        let activation = (k < last).then_some(m.activation);
        dense(
            s,
            layer,
            from,
            layout.buf[(k + 1) % 2],
            layout.layers[k],
            activation,
            math,
        );
    }
    s.end();
    b.function(None, &[], &[], &f)
}

/// buf0[i] = f32((f64(obs[i]) - mean[i]) / denom[i]), as the engine computes it.
fn normalize(s: &mut InstructionSink, obs_dim: usize, layout: &Layout) {
    let denom = layout.norm + 8 * obs_dim as u32;
    s.i32_const(0).local_set(IPTR);
    s.loop_(BlockType::Empty);
    s.local_get(IPTR); // store address
    s.local_get(IPTR)
        .f32_load(mem(layout.obs, 2))
        .f64_promote_f32();
    s.local_get(IPTR)
        .i32_const(1)
        .i32_shl()
        .f64_load(mem(layout.norm, 3));
    s.f64_sub();
    s.local_get(IPTR)
        .i32_const(1)
        .i32_shl()
        .f64_load(mem(denom, 3));
    s.f64_div()
        .f32_demote_f64()
        .f32_store(mem(layout.buf[0], 2));
    s.local_get(IPTR).i32_const(4).i32_add().local_tee(IPTR);
    s.i32_const(4 * obs_dim as i32).i32_ne().br_if(0);
    s.end();
}

fn dense(
    s: &mut InstructionSink,
    layer: &Dense,
    from: u32,
    to: u32,
    weights: u32,
    activation: Option<Activation>,
    math: &Math,
) {
    s.i32_const(weights as i32).local_set(WPTR);
    s.i32_const(to as i32).local_set(OPTR);
    let all = blocks(layer.outputs);
    let full = all.iter().filter(|&&g| g == BLOCK).count();
    if full > 0 {
        s.i32_const(full as i32).local_set(COUNT);
        s.loop_(BlockType::Empty);
        block(s, layer.inputs, BLOCK, from, activation, math);
        s.local_get(COUNT).i32_const(1).i32_sub().local_tee(COUNT);
        s.br_if(0).end();
    }
    if let Some(&rest) = all.last().filter(|&&g| g != BLOCK) {
        block(s, layer.inputs, rest, from, activation, math);
    }
}

/// One block of `groups` x 4 outputs: bias, then the inputs' contributions, then the
/// activation, stored at OPTR. Advances WPTR and OPTR.
fn block(
    s: &mut InstructionSink,
    inputs: usize,
    groups: usize,
    from: u32,
    activation: Option<Activation>,
    math: &Math,
) {
    let g = groups as u32;
    for j in 0..g {
        s.local_get(WPTR)
            .v128_load(mem(16 * j, 4))
            .local_set(ACC + j);
    }
    s.local_get(WPTR)
        .i32_const(16 * g as i32)
        .i32_add()
        .local_set(WPTR);
    // Unroll the input loop where the input count allows.
    let unroll = [4u32, 2, 1]
        .into_iter()
        .find(|u| inputs.is_multiple_of(*u as usize))
        .unwrap_or(1);
    s.i32_const(from as i32).local_set(IPTR);
    s.loop_(BlockType::Empty);
    for u in 0..unroll {
        s.local_get(IPTR)
            .v128_load32_splat(mem(4 * u, 2))
            .local_set(X);
        for j in 0..g {
            s.local_get(ACC + j);
            s.local_get(X);
            s.local_get(WPTR).v128_load(mem(16 * (g * u + j), 4));
            s.f32x4_mul().f32x4_add().local_set(ACC + j);
        }
    }
    s.local_get(WPTR)
        .i32_const((16 * g * unroll) as i32)
        .i32_add()
        .local_set(WPTR);
    s.local_get(IPTR)
        .i32_const(4 * unroll as i32)
        .i32_add()
        .local_tee(IPTR);
    s.i32_const((from + 4 * inputs as u32) as i32)
        .i32_ne()
        .br_if(0);
    s.end();
    for j in 0..g {
        s.local_get(OPTR);
        activate(s, ACC + j, activation, math);
        s.v128_store(mem(16 * j, 4));
    }
    s.local_get(OPTR)
        .i32_const(16 * g as i32)
        .i32_add()
        .local_set(OPTR);
}

/// Pushes activation(local x) on the stack.
fn activate(s: &mut InstructionSink, x: u32, activation: Option<Activation>, math: &Math) {
    match activation {
        None => {
            s.local_get(x);
        }
        Some(Activation::Relu) => {
            s.local_get(x);
            v128_splat_f32(s, 0.0);
            s.f32x4_max();
        }
        // x >= 0 ? x : e^x - 1
        Some(Activation::Elu) => {
            s.local_get(x);
            s.local_get(x);
            v128_splat_f32(s, 0.0);
            s.f32x4_min().call(math.exp4);
            v128_splat_f32(s, 1.0);
            s.f32x4_sub();
            s.local_get(x);
            v128_splat_f32(s, 0.0);
            s.f32x4_ge().v128_bitselect();
        }
        Some(Activation::Tanh) => {
            s.local_get(x).call(math.tanh4);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packing_pads_outputs_and_keeps_every_weight_once() {
        let layer = Dense {
            inputs: 3,
            outputs: 21,
            weight: (0..63).map(|v| v as f32 + 1.0).collect(),
            bias: (0..21).map(|v| -(v as f32) - 1.0).collect(),
        };
        assert_eq!(blocks(21), vec![4, 2]);
        let p = pack(&layer);
        // 24 padded outputs x (3 inputs + bias)
        assert_eq!(p.len(), 24 * 4);
        let mut seen: Vec<f32> = p.iter().copied().filter(|&v| v != 0.0).collect();
        seen.sort_by(f32::total_cmp);
        let mut all: Vec<f32> = layer.weight.iter().chain(&layer.bias).copied().collect();
        all.sort_by(f32::total_cmp);
        assert_eq!(seen, all);
        // second input of output 17 (block 2, group 0, lane 1): after the block's bias (8)
        // and the first input's row (8)
        let block2 = 16 * 4;
        assert_eq!(p[block2 + 8 + 8 + 1], layer.weight[17 * 3 + 1]);
    }
}
