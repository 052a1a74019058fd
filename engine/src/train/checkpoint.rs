//! A checkpoint: the networks', normalizer's and optimizers' tensors as safetensors bytes,
//! and the loop's state as JSON. The one place that encodes and decodes both, for the run
//! directory, the database and the policy export alike.

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use super::{Progress, TrainError};
use crate::nn::NamedTensor;
use crate::rl::normalizer::Normalizer;

/// The training state besides the tensors.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrainState {
    pub progress: Progress,
    /// Optimizer counters and learning rates, by name.
    pub optimizers: Vec<OptimizerState>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct OptimizerState {
    pub name: String,
    pub step: u64,
    pub learning_rate: f64,
}

/// Safetensors bytes (networks, normalizer, optimizer moments) and the state.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    pub weights: Vec<u8>,
    pub state: TrainState,
}

impl Checkpoint {
    /// From stored parts: the safetensors bytes and the state's JSON.
    pub fn decode(weights: Vec<u8>, state_json: &str) -> Result<Self, TrainError> {
        let state = serde_json::from_str(state_json)
            .map_err(|e| TrainError::Checkpoint(format!("state: {e}")))?;
        Ok(Self { weights, state })
    }

    /// The state as stored beside the weights.
    pub fn state_json(&self) -> Result<String, TrainError> {
        serde_json::to_string_pretty(&self.state)
            .map_err(|e| TrainError::Checkpoint(format!("state: {e}")))
    }

    /// The iteration the checkpoint was taken after.
    pub fn iteration(&self) -> u64 {
        self.state.progress.iteration
    }
}

/// A checkpoint's tensors by name: network parameters and optimizer moments in f32, the
/// observation normalizer's statistics in f64 (its running mean over millions of steps
/// needs the precision).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tensors {
    pub f32: Vec<NamedTensor>,
    pub f64: Vec<(String, Vec<f64>)>,
}

impl Tensors {
    pub fn extend(&mut self, tensors: impl IntoIterator<Item = NamedTensor>) {
        self.f32.extend(tensors);
    }

    /// Adds a one-dimensional f64 tensor.
    pub fn push_f64(&mut self, name: &str, data: Vec<f64>) {
        self.f64.push((name.to_string(), data));
    }

    pub fn get(&self, name: &str) -> Option<&NamedTensor> {
        self.f32.iter().find(|t| t.name == name)
    }

    pub fn get_f64(&self, name: &str) -> Option<&[f64]> {
        self.f64
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, d)| d.as_slice())
    }

    /// A running normalizer as `<prefix>.mean`, `.var` and `.count`.
    pub fn push_normalizer(&mut self, prefix: &str, n: &Normalizer) {
        self.push_f64(&format!("{prefix}.mean"), n.mean.clone());
        self.push_f64(&format!("{prefix}.var"), n.var.clone());
        self.push_f64(&format!("{prefix}.count"), vec![n.count as f64]);
    }

    /// Reads back what [`Tensors::push_normalizer`] wrote.
    pub fn load_normalizer(&self, prefix: &str, n: &mut Normalizer) -> Result<(), TrainError> {
        n.mean = self.f64_values(&format!("{prefix}.mean"))?;
        n.var = self.f64_values(&format!("{prefix}.var"))?;
        n.count = self.count(&format!("{prefix}.count"))?;
        Ok(())
    }

    /// The f64 tensor `name`, which must be there.
    pub fn f64_values(&self, name: &str) -> Result<Vec<f64>, TrainError> {
        self.get_f64(name)
            .map(<[f64]>::to_vec)
            .ok_or_else(|| TrainError::Checkpoint(format!("lacks `{name}`")))
    }

    /// A count saved as a one-value f64 tensor.
    pub fn count(&self, name: &str) -> Result<u64, TrainError> {
        Ok(self.f64_values(name)?.first().copied().unwrap_or(0.0) as u64)
    }

    /// The safetensors bytes (little-endian, the order safetensors sorts them in).
    pub fn encode(&self) -> Result<Vec<u8>, TrainError> {
        let bytes_f32: Vec<Vec<u8>> = self
            .f32
            .iter()
            .map(|t| t.data.iter().flat_map(|x| x.to_le_bytes()).collect())
            .collect();
        let bytes_f64: Vec<Vec<u8>> = self
            .f64
            .iter()
            .map(|(_, d)| d.iter().flat_map(|x| x.to_le_bytes()).collect())
            .collect();
        let views = self
            .f32
            .iter()
            .zip(&bytes_f32)
            .map(|(t, b)| (t.name.as_str(), Dtype::F32, t.shape.clone(), b))
            .chain(
                self.f64
                    .iter()
                    .zip(&bytes_f64)
                    .map(|((n, d), b)| (n.as_str(), Dtype::F64, vec![d.len()], b)),
            )
            .map(|(name, dtype, shape, bytes)| Ok((name, TensorView::new(dtype, shape, bytes)?)))
            .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()
            .map_err(bad)?;
        safetensors::tensor::serialize(views, None).map_err(bad)
    }

    /// Reads what [`Tensors::encode`] wrote; f32 and f64 tensors only.
    pub fn decode(bytes: &[u8]) -> Result<Self, TrainError> {
        let file = SafeTensors::deserialize(bytes).map_err(bad)?;
        let mut out = Self::default();
        for (name, view) in file.tensors() {
            let data = view.data();
            match view.dtype() {
                Dtype::F32 => out.f32.push(NamedTensor {
                    shape: view.shape().to_vec(),
                    data: data
                        .chunks_exact(4)
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                        .collect(),
                    name,
                }),
                Dtype::F64 => out.f64.push((
                    name,
                    data.chunks_exact(8)
                        .map(|b| {
                            f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
                        })
                        .collect(),
                )),
                other => {
                    return Err(TrainError::Checkpoint(format!(
                        "tensor `{name}` has dtype {other:?}; expected F32 or F64"
                    )))
                }
            }
        }
        Ok(out)
    }
}

fn bad(e: safetensors::SafeTensorError) -> TrainError {
    TrainError::Checkpoint(e.to_string())
}
