//! A checkpoint: the networks', normalizer's and optimizers' tensors as safetensors bytes,
//! and the loop's state as JSON. The one place that encodes and decodes both, for the run
//! directory, the database and the policy export alike.

use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use super::{Progress, TrainError};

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

pub(super) fn serialize(tensors: &[(String, Tensor)]) -> Result<Vec<u8>, TrainError> {
    safetensors::tensor::serialize(tensors.iter().map(|(k, t)| (k.as_str(), t)), None)
        .map_err(|e| TrainError::Checkpoint(e.to_string()))
}
