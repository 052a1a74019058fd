//! A multi-layer perceptron: dense layers with an activation between them and the identity
//! after the last. The network holds its sizes and its workspace; the parameters are a
//! flat slice the caller owns (see the module `nn`).
//!
//! `forward` keeps each layer's input, which is all `backward` needs: the weight gradient
//! of a layer is dL/dz^T x, its input gradient dL/dz W, and the activation's derivative is
//! read from its output. Both passes split the batch into the chunks of `workspace`.

use std::ops::Range;

use rand::Rng;
use rayon::prelude::*;

use super::activation::Activation;
use super::dense::Dense;
use super::workspace::{sum_grads, Chunk, Workspace, CHUNK_ROWS};
use super::{check_len, NnError};

pub struct Mlp {
    sizes: Vec<usize>,
    layers: Vec<Dense>,
    param_count: usize,
    workspace: Workspace,
}

/// A parameter tensor under its checkpoint name, its data row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedTensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl Mlp {
    /// Layers `sizes[0] -> sizes[1] -> ...`, with `activation` after each but the last.
    pub fn new(sizes: &[usize], activation: Activation) -> Result<Self, NnError> {
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(NnError::Sizes(sizes.to_vec()));
        }
        let last = sizes.len() - 2;
        let mut offset = 0;
        let layers: Vec<Dense> = sizes
            .windows(2)
            .enumerate()
            .map(|(i, w)| {
                let layer = Dense {
                    inputs: w[0],
                    outputs: w[1],
                    offset,
                    activation: (i < last).then_some(activation),
                };
                offset = layer.range().end;
                layer
            })
            .collect();
        Ok(Self {
            sizes: sizes.to_vec(),
            layers,
            param_count: offset,
            workspace: Workspace::default(),
        })
    }

    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Values in the parameter buffer (and in the gradient buffer) of this network.
    pub fn param_count(&self) -> usize {
        self.param_count
    }

    /// Draws the parameters as torch's `nn.Linear` does by default, which rsl_rl keeps:
    /// each layer's weight (row-major) and then its bias from U(-1/sqrt(fan_in),
    /// 1/sqrt(fan_in)), layer by layer, so a seeded `rng` fixes the network.
    pub fn init(&self, params: &mut [f32], rng: &mut impl Rng) -> Result<(), NnError> {
        check_len("parameters", self.param_count, params.len())?;
        for layer in &self.layers {
            let bound = 1.0 / (layer.inputs as f32).sqrt();
            for p in &mut params[layer.range()] {
                *p = rng.random_range(-bound..bound);
            }
        }
        Ok(())
    }

    /// [`Mlp::forward`] for callers that hold the network shared: a fresh workspace per
    /// call, so no backward pass can follow. For evaluation and export checks, not for
    /// the training loop.
    pub fn predict(&self, params: &[f32], input: &[f32]) -> Result<Vec<f32>, NnError> {
        let mut net = Self {
            sizes: self.sizes.clone(),
            layers: self.layers.clone(),
            param_count: self.param_count,
            workspace: Workspace::default(),
        };
        let rows = input.len() / self.inputs();
        let mut output = vec![0.0; rows * self.outputs()];
        net.forward(params, input, &mut output)?;
        Ok(output)
    }

    pub fn inputs(&self) -> usize {
        self.sizes[0]
    }

    pub fn outputs(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// `output` (`[rows, outputs]`) = the network on `input` (`[rows, inputs]`), on the
    /// threads of the current rayon pool. Keeps what [`Mlp::backward`] needs.
    pub fn forward(
        &mut self,
        params: &[f32],
        input: &[f32],
        output: &mut [f32],
    ) -> Result<(), NnError> {
        check_len("parameters", self.param_count, params.len())?;
        let (inputs, outputs) = (self.inputs(), self.outputs());
        if !input.len().is_multiple_of(inputs) {
            return Err(NnError::Rows {
                what: "input",
                width: inputs,
                got: input.len(),
            });
        }
        let rows = input.len() / inputs;
        check_len("output", rows * outputs, output.len())?;
        let layers = &self.layers;
        let chunks = self
            .workspace
            .for_forward(&self.sizes, self.param_count, rows);
        // A batch of one chunk (SAC's 256 rows, acting) stays on the calling thread: the
        // hand-off to the pool would cost more than the work.
        if let [chunk] = chunks {
            forward_chunk(layers, params, chunk, input, output);
            return Ok(());
        }
        chunks
            .par_iter_mut()
            .zip(input.par_chunks(CHUNK_ROWS * inputs))
            .zip(output.par_chunks_mut(CHUNK_ROWS * outputs))
            .for_each(|((chunk, x), y)| forward_chunk(layers, params, chunk, x, y));
        Ok(())
    }

    /// The backward pass of the last [`Mlp::forward`], which must have had the same
    /// `params`: from `output_grad` = dL/d(output), writes dL/d(parameters) into
    /// `param_grads` (overwriting it; same layout as the parameters) and dL/d(input) into
    /// `input_grads` (`[rows, inputs]`), each only when given. An actor step through a
    /// critic, say, asks the critic for input gradients alone.
    pub fn backward(
        &mut self,
        params: &[f32],
        output_grad: &[f32],
        param_grads: Option<&mut [f32]>,
        input_grads: Option<&mut [f32]>,
    ) -> Result<(), NnError> {
        check_len("parameters", self.param_count, params.len())?;
        let (inputs, outputs) = (self.inputs(), self.outputs());
        let (rows, chunks) = self.workspace.for_backward().ok_or(NnError::NoForward)?;
        check_len("output gradient", rows * outputs, output_grad.len())?;
        if let Some(g) = &param_grads {
            check_len("parameter gradients", self.param_count, g.len())?;
        }
        if let Some(dx) = &input_grads {
            check_len("input gradients", rows * inputs, dx.len())?;
        }
        let layers = &self.layers;
        let weight_grads = param_grads.is_some();
        let dy = output_grad.par_chunks(CHUNK_ROWS * outputs);
        match (&mut *chunks, input_grads) {
            // one chunk: on the calling thread, as in `forward`
            ([chunk], dx) => backward_chunk(layers, params, chunk, output_grad, weight_grads, dx),
            (chunks, Some(dx)) => chunks
                .par_iter_mut()
                .zip(dy)
                .zip(dx.par_chunks_mut(CHUNK_ROWS * inputs))
                .for_each(|((chunk, dy), dx)| {
                    backward_chunk(layers, params, chunk, dy, weight_grads, Some(dx))
                }),
            (chunks, None) => chunks.par_iter_mut().zip(dy).for_each(|(chunk, dy)| {
                backward_chunk(layers, params, chunk, dy, weight_grads, None)
            }),
        }
        if let Some(g) = param_grads {
            sum_grads(chunks, g);
        }
        Ok(())
    }

    /// Each tensor's name, shape and range in the parameter buffer: `{prefix}.{i}.weight`
    /// `[out, in]` and `{prefix}.{i}.bias` `[out]`, the names and shapes of torch's and
    /// candle's `Linear` layers, which the checkpoints use.
    fn tensors<'a>(
        &'a self,
        prefix: &'a str,
    ) -> impl Iterator<Item = (String, Vec<usize>, Range<usize>)> + 'a {
        self.layers.iter().enumerate().flat_map(move |(i, l)| {
            [
                (
                    format!("{prefix}.{i}.weight"),
                    vec![l.outputs, l.inputs],
                    l.weight_range(),
                ),
                (
                    format!("{prefix}.{i}.bias"),
                    vec![l.outputs],
                    l.bias_range(),
                ),
            ]
        })
    }

    /// The parameters (or their gradients) as named tensors.
    pub fn to_named(&self, prefix: &str, params: &[f32]) -> Result<Vec<NamedTensor>, NnError> {
        check_len("parameters", self.param_count, params.len())?;
        Ok(self
            .tensors(prefix)
            .map(|(name, shape, range)| NamedTensor {
                name,
                shape,
                data: params[range].to_vec(),
            })
            .collect())
    }

    /// Fills `params` from the tensors of [`Mlp::to_named`]'s names and shapes, found by
    /// name in `tensors` (which may hold others).
    pub fn load_named(
        &self,
        prefix: &str,
        tensors: &[NamedTensor],
        params: &mut [f32],
    ) -> Result<(), NnError> {
        check_len("parameters", self.param_count, params.len())?;
        for (name, shape, range) in self.tensors(prefix) {
            load_tensor(tensors, &name, &shape, &mut params[range])?;
        }
        Ok(())
    }
}

/// Copies the tensor `name` of `tensors` into `dst`; it must be there with `shape` (and
/// `dst.len()` values).
pub fn load_tensor(
    tensors: &[NamedTensor],
    name: &str,
    shape: &[usize],
    dst: &mut [f32],
) -> Result<(), NnError> {
    let t = tensors
        .iter()
        .find(|t| t.name == name)
        .ok_or_else(|| NnError::MissingTensor(name.to_string()))?;
    if t.shape != shape || t.data.len() != dst.len() {
        return Err(NnError::TensorShape {
            name: name.to_string(),
            expected: shape.to_vec(),
            got: t.shape.clone(),
            len: t.data.len(),
        });
    }
    dst.copy_from_slice(&t.data);
    Ok(())
}

/// The forward pass over one chunk's rows `x`, into its rows `y` of the output.
fn forward_chunk(layers: &[Dense], params: &[f32], chunk: &mut Chunk, x: &[f32], y: &mut [f32]) {
    let rows = x.len() / layers[0].inputs;
    chunk.acts[0][..x.len()].copy_from_slice(x);
    for (i, layer) in layers.iter().enumerate() {
        let (done, rest) = chunk.acts.split_at_mut(i + 1);
        let input = &done[i][..rows * layer.inputs];
        match rest.first_mut() {
            Some(next) => layer.forward(params, input, &mut next[..rows * layer.outputs]),
            None => layer.forward(params, input, y),
        }
    }
}

/// The backward pass over one chunk, from its rows `dy` of dL/d(output): the chunk's
/// weight gradients into its own buffer when `weight_grads`, its rows of dL/d(input) into
/// `dx` when given.
fn backward_chunk(
    layers: &[Dense],
    params: &[f32],
    chunk: &mut Chunk,
    dy: &[f32],
    weight_grads: bool,
    mut dx: Option<&mut [f32]>,
) {
    let Chunk {
        acts,
        deltas,
        grads,
    } = chunk;
    let rows = dy.len() / layers[layers.len() - 1].outputs;
    deltas[layers.len() - 1][..dy.len()].copy_from_slice(dy);
    for (i, layer) in layers.iter().enumerate().rev() {
        let (below, from_here) = deltas.split_at_mut(i);
        let delta = &mut from_here[0][..rows * layer.outputs];
        let x = &acts[i][..rows * layer.inputs];
        // A layer's output is the next one's input; the output layer's is not needed
        // (the identity's derivative is 1).
        let y = acts
            .get(i + 1)
            .map_or(&[][..], |a| &a[..rows * layer.outputs]);
        let g = if weight_grads {
            Some(&mut grads[layer.range()])
        } else {
            None
        };
        // dL/d(input of layer i) is the previous layer's delta, or the network's input
        // gradient for the first layer.
        let input_grad = match below.last_mut() {
            Some(d) => Some(&mut d[..rows * layer.inputs]),
            None => dx.take(),
        };
        layer.backward(params, x, y, delta, g, input_grad);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Adam;
    use crate::testing::candle_mlp as reference;
    use crate::testing::{assert_close, central_difference, random as uniform};
    use candle_core::{Device, Tensor, Var};
    use candle_nn::VarMap;
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    /// A candle MLP drawn with the engine's initialization, and its parameters as named
    /// tensors.
    fn candle_net(
        sizes: &[usize],
        activation: Activation,
        rng: &mut Pcg64,
    ) -> (reference::Mlp, VarMap, Vec<NamedTensor>) {
        let varmap = VarMap::new();
        let net = reference::Mlp::new(&varmap, "net", sizes, activation, rng, &Device::Cpu)
            .expect("candle MLP");
        let named = reference::named_vars(&varmap)
            .into_iter()
            .map(|(name, var)| NamedTensor {
                shape: var.dims().to_vec(),
                data: var.flatten_all().and_then(|t| t.to_vec1()).expect("f32"),
                name,
            })
            .collect();
        (net, varmap, named)
    }

    #[test]
    fn forward_and_gradients_match_candle_autograd() -> candle_core::Result<()> {
        let mut rng = Pcg64::seed_from_u64(7);
        // Three chunks, the last one short.
        let (sizes, rows) = ([7, 33, 20, 5], 2 * CHUNK_ROWS + 76);
        for activation in [Activation::Elu, Activation::Tanh, Activation::Relu] {
            let (candle, varmap, named) = candle_net(&sizes, activation, &mut rng);
            let x = uniform(&mut rng, rows * sizes[0], 2.0);
            let g = uniform(&mut rng, rows * sizes[3], 1.0);
            // candle: L = sum(y * g), so dL/dy = g.
            let xv = Var::from_slice(&x, (rows, sizes[0]), &Device::Cpu)?;
            let y = candle.forward(xv.as_tensor())?;
            let gt = Tensor::from_slice(&g, (rows, sizes[3]), &Device::Cpu)?;
            let store = (&y * &gt)?.sum_all()?.backward()?;
            let want_y = y.flatten_all()?.to_vec1::<f32>()?;
            let grad_of = |t: &Tensor| -> candle_core::Result<Vec<f32>> {
                store.get(t).expect("a gradient").flatten_all()?.to_vec1()
            };
            let want_dx = grad_of(xv.as_tensor())?;

            let mut net = Mlp::new(&sizes, activation).expect("sizes");
            let mut params = vec![0.0; net.param_count()];
            net.load_named("net", &named, &mut params).expect("names");
            let mut out = vec![0.0; rows * sizes[3]];
            net.forward(&params, &x, &mut out).expect("forward");
            assert_close(&format!("{activation:?} output"), &out, &want_y, 1e-5);
            for (weights, inputs) in [(true, true), (true, false), (false, true), (false, false)] {
                let mut grads = vec![f32::NAN; net.param_count()];
                let mut dx = vec![f32::NAN; rows * sizes[0]];
                net.backward(
                    &params,
                    &g,
                    weights.then_some(&mut grads[..]),
                    inputs.then_some(&mut dx[..]),
                )
                .expect("backward");
                let case = format!("{activation:?}, weights {weights}, inputs {inputs}");
                if weights {
                    for t in net.to_named("net", &grads).expect("layout") {
                        let var = reference::named_vars(&varmap)
                            .into_iter()
                            .find(|(n, _)| *n == t.name)
                            .expect("the same names")
                            .1;
                        let want = grad_of(var.as_tensor())?;
                        assert_close(&format!("{case}: {}", t.name), &t.data, &want, 1e-5);
                    }
                } else {
                    assert!(grads.iter().all(|g| g.is_nan()), "{case}: grads written");
                }
                if inputs {
                    assert_close(&format!("{case}: input"), &dx, &want_dx, 1e-5);
                } else {
                    assert!(dx.iter().all(|g| g.is_nan()), "{case}: dx written");
                }
            }
        }
        Ok(())
    }

    /// L = sum(net(x) * g), accumulated in f64.
    fn loss(net: &mut Mlp, params: &[f32], x: &[f32], g: &[f32]) -> f64 {
        let mut out = vec![0.0; g.len()];
        net.forward(params, x, &mut out).expect("forward");
        out.iter().zip(g).map(|(&y, &g)| y as f64 * g as f64).sum()
    }

    /// The forward pass is f32, so the quotient carries ~1e-7 |L| / h of rounding: h = 3e-3
    /// balances that against the step's own error (ELU's second derivative jumps at 0).
    /// ELU and tanh only: near a ReLU kink the difference quotient says nothing (the candle
    /// comparison covers ReLU).
    #[test]
    fn gradients_match_finite_differences() {
        let mut rng = Pcg64::seed_from_u64(11);
        let (sizes, rows, h) = ([4, 6, 5, 3], 9, 3e-3);
        for activation in [Activation::Elu, Activation::Tanh] {
            let mut net = Mlp::new(&sizes, activation).expect("sizes");
            let params = uniform(&mut rng, net.param_count(), 0.8);
            let x = uniform(&mut rng, rows * sizes[0], 1.5);
            let g = uniform(&mut rng, rows * sizes[3], 1.0);
            let mut out = vec![0.0; g.len()];
            net.forward(&params, &x, &mut out).expect("forward");
            let mut grads = vec![0.0; net.param_count()];
            let mut dx = vec![0.0; x.len()];
            net.backward(&params, &g, Some(&mut grads), Some(&mut dx))
                .expect("backward");
            let close = |what: &str, i: usize, analytic: f32, fd: f64| {
                let err = (fd - analytic as f64).abs();
                assert!(
                    err < 2e-3 * (analytic.abs() as f64).max(0.1),
                    "{activation:?} {what}[{i}]: {analytic} vs {fd}"
                );
            };
            for (i, &analytic) in grads.iter().enumerate() {
                let fd = central_difference(|p| loss(&mut net, p, &x, &g), &params, i, h);
                close("parameter", i, analytic, fd);
            }
            for (i, &analytic) in dx.iter().enumerate() {
                let fd = central_difference(|x| loss(&mut net, &params, x, &g), &x, i, h);
                close("input", i, analytic, fd);
            }
        }
    }

    /// A few Adam steps on an MSE loss; returns the gradients, input gradients and
    /// parameters after each step.
    fn train_steps(threads: usize, steps: usize) -> Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool");
        let mut rng = Pcg64::seed_from_u64(5);
        let (sizes, rows) = ([20, 48, 32, 6], 2 * CHUNK_ROWS + 300);
        let mut net = Mlp::new(&sizes, Activation::Elu).expect("sizes");
        let mut params = uniform(&mut rng, net.param_count(), 0.3);
        let x = uniform(&mut rng, rows * sizes[0], 1.0);
        let target = uniform(&mut rng, rows * sizes[3], 1.0);
        let mut adam = Adam::new(net.param_count(), 1e-2);
        let mut out = vec![0.0; target.len()];
        let mut dy = vec![0.0; target.len()];
        let mut grads = vec![0.0; net.param_count()];
        let mut dx = vec![0.0; x.len()];
        pool.install(|| {
            (0..steps)
                .map(|_| {
                    net.forward(&params, &x, &mut out).expect("forward");
                    // d/dy mean((y - t)^2) = 2 (y - t) / n
                    let n = out.len() as f32;
                    for ((d, y), t) in dy.iter_mut().zip(&out).zip(&target) {
                        *d = 2.0 * (y - t) / n;
                    }
                    net.backward(&params, &dy, Some(&mut grads), Some(&mut dx))
                        .expect("backward");
                    adam.step_clipped(&mut params, &grads, Some(0.05))
                        .expect("lengths");
                    (grads.clone(), dx.clone(), params.clone())
                })
                .collect()
        })
    }

    #[test]
    fn one_and_two_threads_give_the_same_bits() {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let (one, two) = (train_steps(1, 3), train_steps(2, 3));
        for (step, (a, b)) in one.iter().zip(&two).enumerate() {
            assert_eq!(bits(&a.0), bits(&b.0), "gradients at step {step}");
            assert_eq!(bits(&a.1), bits(&b.1), "input gradients at step {step}");
            assert_eq!(bits(&a.2), bits(&b.2), "parameters at step {step}");
        }
        assert_ne!(bits(&one[0].2), bits(&one[2].2), "the parameters move");
    }

    #[test]
    fn named_tensors_round_trip_and_bad_ones_are_refused() {
        let net = Mlp::new(&[3, 4, 2], Activation::Tanh).expect("sizes");
        let params: Vec<f32> = (0..net.param_count()).map(|i| i as f32).collect();
        let named = net.to_named("actor", &params).expect("layout");
        let names: Vec<&str> = named.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "actor.0.weight",
                "actor.0.bias",
                "actor.1.weight",
                "actor.1.bias"
            ]
        );
        assert_eq!(named[0].shape, [4, 3]);
        assert_eq!(named[3].data, [24.0, 25.0]);
        let mut back = vec![0.0; net.param_count()];
        net.load_named("actor", &named, &mut back).expect("names");
        assert_eq!(back, params);

        let missing = &named[1..];
        assert_eq!(
            net.load_named("actor", missing, &mut back),
            Err(NnError::MissingTensor("actor.0.weight".into()))
        );
        let mut wrong = named.clone();
        wrong[1].shape = vec![5];
        assert!(matches!(
            net.load_named("actor", &wrong, &mut back),
            Err(NnError::TensorShape { .. })
        ));
    }

    #[test]
    fn lengths_that_do_not_fit_are_errors() {
        assert!(Mlp::new(&[3], Activation::Elu).is_err());
        assert!(Mlp::new(&[3, 0, 2], Activation::Elu).is_err());
        let mut net = Mlp::new(&[3, 4, 2], Activation::Elu).expect("sizes");
        let params = vec![0.1; net.param_count()];
        let mut out = vec![0.0; 4];
        assert_eq!(
            net.backward(&params, &out, None, None),
            Err(NnError::NoForward)
        );
        assert!(matches!(
            net.forward(&params, &[0.0; 7], &mut out),
            Err(NnError::Rows { .. })
        ));
        assert!(net.forward(&params[1..], &[0.0; 6], &mut out).is_err());
        net.forward(&params, &[0.0; 6], &mut out).expect("two rows");
        assert!(net.backward(&params, &out[..2], None, None).is_err());
        let mut dx = vec![0.0; 5];
        assert!(net.backward(&params, &out, None, Some(&mut dx)).is_err());
    }
}
