//! Empirical observation normalization (rsl_rl `EmpiricalNormalization`): running mean
//! and variance of everything seen during rollouts, applied as (x - mean) / (std + eps).
//! Its statistics are saved with the policy's weights, so an exported policy needs no
//! separate file.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: u64,
}

/// rsl_rl's epsilon.
pub const EPS: f64 = 1e-2;

impl Normalizer {
    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 0,
        }
    }

    /// Merges a batch (rows of `dim`) into the running statistics (Chan et al.).
    pub fn update(&mut self, batch: &[f32]) {
        let dim = self.mean.len();
        let n = (batch.len() / dim) as u64;
        if n == 0 {
            return;
        }
        let total = self.count + n;
        let rate = n as f64 / total as f64;
        for j in 0..dim {
            let col = batch.iter().skip(j).step_by(dim).map(|&x| x as f64);
            let bmean = col.clone().sum::<f64>() / n as f64;
            let bvar = col.map(|x| (x - bmean).powi(2)).sum::<f64>() / n as f64;
            let delta = bmean - self.mean[j];
            let var0 = if self.count == 0 { 0.0 } else { self.var[j] };
            self.mean[j] += rate * delta;
            self.var[j] = var0 + rate * (bvar - var0 + delta * delta * (1.0 - rate));
        }
        self.count = total;
    }

    pub fn apply(&self, obs: &[f32], out: &mut [f32]) {
        let dim = self.mean.len();
        for (i, (o, x)) in out.iter_mut().zip(obs).enumerate() {
            let j = i % dim;
            *o = ((*x as f64 - self.mean[j]) / (self.var[j].sqrt() + EPS)) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_statistics_match_the_whole_sample() {
        let data: Vec<f32> = (0..200).map(|i| ((i * 37) % 101) as f32 * 0.1).collect();
        let mut n = Normalizer::new(2);
        for chunk in data.chunks(26) {
            n.update(chunk);
        }
        for j in 0..2 {
            let col: Vec<f64> = data.iter().skip(j).step_by(2).map(|&x| x as f64).collect();
            let mean = col.iter().sum::<f64>() / col.len() as f64;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((n.mean[j] - mean).abs() < 1e-9);
            assert!((n.var[j] - var).abs() < 1e-9);
        }
    }
}
