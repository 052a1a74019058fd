//! PPO's discrete actions: one categorical over `bins` evenly spaced values per action
//! dimension, from the actor's logits, optionally smoothed by GAGE (algorithm 3).
//! Sampling, log-probability, entropy and their gradients written out by hand.
//!
//! Smoothing divides a dimension's logits z by tau = max(1, max z - min z) / |delta_z,LB|,
//! so that the smoothed logits span at most |delta_z,LB| and every bin keeps at least the
//! floor probability. tau depends on the logits, and the gradient goes through it (as
//! autograd's does on the same expression): the objective is the paper's loss of the
//! smoothed policy, nothing detached.

use rand::Rng;

use super::gage;

/// One dimension's temperature and the bins it came from: tau, and when tau moves with
/// the logits (their range is above 1), the argmax and argmin it moves with.
struct Temperature {
    tau: f32,
    moving: Option<(usize, usize)>,
}

fn temperature(z: &[f32], dz_lb: Option<f64>) -> Temperature {
    let Some(dz) = dz_lb else {
        return Temperature {
            tau: 1.0,
            moving: None,
        };
    };
    let (mut hi, mut lo) = (0, 0);
    for (k, &v) in z.iter().enumerate() {
        if v > z[hi] {
            hi = k;
        }
        if v < z[lo] {
            lo = k;
        }
    }
    let range = z[hi] - z[lo];
    Temperature {
        tau: range.max(1.0) / dz.abs() as f32,
        moving: (range > 1.0).then_some((hi, lo)),
    }
}

/// log softmax(z / tau) into `out`.
fn log_softmax(z: &[f32], tau: f32, out: &mut [f32]) {
    let max = z.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v / tau));
    let sum: f32 = z.iter().map(|&v| (v / tau - max).exp()).sum();
    let log_sum = sum.ln();
    for (o, &v) in out.iter_mut().zip(z) {
        *o = v / tau - max - log_sum;
    }
}

/// Per row of `logits` (`[rows, dims * bins]`) and its bin indices `actions`
/// (`[rows, dims]`): each dimension's (smoothed) log-probabilities into `log_p`, log pi(a|s)
/// = sum_d log p_d(a_d) into `log_prob`, and the entropy sum_d H_d into `entropy`.
pub fn evaluate(
    logits: &[f32],
    bins: usize,
    dz_lb: Option<f64>,
    actions: &[f32],
    log_p: &mut [f32],
    log_prob: &mut [f32],
    entropy: &mut [f32],
) {
    let dims = actions.len() / log_prob.len();
    for (row, (lp, h)) in log_prob.iter_mut().zip(entropy.iter_mut()).enumerate() {
        (*lp, *h) = (0.0, 0.0);
        for d in 0..dims {
            let g = (row * dims + d) * bins;
            let (z, out) = (&logits[g..g + bins], &mut log_p[g..g + bins]);
            log_softmax(z, temperature(z, dz_lb).tau, out);
            *lp += out[actions[row * dims + d] as usize];
            *h -= out.iter().map(|&l| l.exp() * l).sum::<f32>();
        }
    }
}

/// The backward pass of a loss of each row's log pi(a_b|s_b) and entropy H_b, with
/// `dlog_prob[b]` = dL/d(log pi_b) and dL/dH_b = `dentropy` for every row, from what
/// [`evaluate`] wrote. Writes dL/dz into `dlogits`. With s = z / tau, p = softmax(s):
/// - d log p(a) / d s_k = [k = a] - p_k
/// - d H_d / d s_k = -p_k (log p_k + H_d)
/// - dL/dz_k = dL/ds_k / tau, plus, when tau moves, dL/dtau = -sum_k dL/ds_k s_k / tau
///   reaching the argmax as +1/|delta_z,LB| and the argmin as -1/|delta_z,LB|
///   (ties: the first index; autograd would share among equal logits).
#[allow(clippy::too_many_arguments)]
pub fn backward(
    logits: &[f32],
    bins: usize,
    dz_lb: Option<f64>,
    actions: &[f32],
    log_p: &[f32],
    dlog_prob: &[f32],
    dentropy: f32,
    dlogits: &mut [f32],
) {
    let dims = actions.len() / dlog_prob.len();
    for (row, &dlp) in dlog_prob.iter().enumerate() {
        for d in 0..dims {
            let g = (row * dims + d) * bins;
            let (z, lp) = (&logits[g..g + bins], &log_p[g..g + bins]);
            let dz = &mut dlogits[g..g + bins];
            let chosen = actions[row * dims + d] as usize;
            let h: f32 = -lp.iter().map(|&l| l.exp() * l).sum::<f32>();
            // dL/ds, kept in dz for now
            for (k, (o, &l)) in dz.iter_mut().zip(lp).enumerate() {
                let p = l.exp();
                let one = if k == chosen { 1.0 } else { 0.0 };
                *o = dlp * (one - p) - dentropy * p * (l + h);
            }
            let t = temperature(z, dz_lb);
            let dtau: f32 = -dz.iter().zip(z).map(|(g, &v)| g * v / t.tau).sum::<f32>() / t.tau;
            for o in dz.iter_mut() {
                *o /= t.tau;
            }
            if let (Some((hi, lo)), Some(dz_lb)) = (t.moving, dz_lb) {
                let step = dtau / dz_lb.abs() as f32;
                dz[hi] += step;
                dz[lo] -= step;
            }
        }
    }
}

/// Per row and action dimension, smooths the logits (when `dz_lb` is set) and draws a bin.
/// Writes the bin indices, the log-probabilities, and the probabilities used.
pub fn sample(
    logits: &[f32],
    bins: usize,
    dz_lb: Option<f64>,
    rng: &mut impl Rng,
    actions: &mut [f32],
    log_probs: &mut [f32],
    probs: &mut [f32],
) {
    let dims = actions.len() / log_probs.len();
    let mut z = vec![0.0f64; bins];
    let mut p = vec![0.0f64; bins];
    for (row, lp) in log_probs.iter_mut().enumerate() {
        let mut total = 0.0f64;
        for d in 0..dims {
            let off = (row * dims + d) * bins;
            for (zi, &l) in z.iter_mut().zip(&logits[off..off + bins]) {
                *zi = l as f64;
            }
            match dz_lb {
                Some(dz) => gage::smoothed_probabilities(&z, dz, &mut p),
                None => gage::softmax(&z, &mut p),
            }
            let u: f64 = rng.random();
            let mut acc = 0.0;
            let mut k = bins - 1;
            for (i, &pi) in p.iter().enumerate() {
                acc += pi;
                if u < acc {
                    k = i;
                    break;
                }
            }
            actions[row * dims + d] = k as f32;
            total += p[k].ln();
            for (dst, &pi) in probs[off..off + bins].iter_mut().zip(&p) {
                *dst = pi as f32;
            }
        }
        *lp = total as f32;
    }
}

/// The most probable bin per action dimension (the deterministic policy).
pub fn argmax_bins(logits: &[f32], bins: usize, out: &mut [f32]) {
    for (o, chunk) in out.iter_mut().zip(logits.chunks(bins)) {
        let mut best = 0;
        for (i, &v) in chunk.iter().enumerate() {
            if v > chunk[best] {
                best = i;
            }
        }
        *o = best as f32;
    }
}

/// Bin index to the policy's normalized action in [-1, 1] (evenly spaced bins).
pub fn bin_value(k: f32, bins: usize) -> f32 {
    -1.0 + 2.0 * k / (bins as f32 - 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{assert_close, central_difference, random};
    use candle_core::{DType, Device, Tensor, Var, D};
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    /// L = sum_b w_b log pi_b + c sum_b H_b.
    fn loss(logits: &[f32], bins: usize, dz: Option<f64>, act: &[f32], w: &[f32], c: f32) -> f64 {
        let rows = w.len();
        let (mut log_p, mut lp, mut h) =
            (vec![0.0; logits.len()], vec![0.0; rows], vec![0.0; rows]);
        evaluate(logits, bins, dz, act, &mut log_p, &mut lp, &mut h);
        (0..rows)
            .map(|b| (w[b] * lp[b]) as f64 + (c * h[b]) as f64)
            .sum()
    }

    /// The candle expression the candle PPO evaluated: the gradient of L with respect to the
    /// logits, and the probabilities.
    fn candle_reference(
        logits: &[f32],
        (rows, dims, bins): (usize, usize, usize),
        dz_lb: Option<f64>,
        actions: &[f32],
        w: &[f32],
        c: f32,
    ) -> candle_core::Result<(Vec<f32>, Vec<f32>)> {
        let dev = Device::Cpu;
        let var = Var::from_slice(logits, (rows, dims, bins), &dev)?;
        let z = var.as_tensor();
        let scaled = match dz_lb {
            Some(dz) => {
                let range = (z.max_keepdim(D::Minus1)? - z.min_keepdim(D::Minus1)?)?;
                let tau = (range.maximum(1.0)? / dz.abs())?;
                z.broadcast_div(&tau)?
            }
            None => z.clone(),
        };
        let log_p = candle_nn::ops::log_softmax(&scaled, D::Minus1)?;
        let p = log_p.exp()?;
        let idx = Tensor::from_slice(actions, (rows, dims), &dev)?
            .to_dtype(DType::U32)?
            .unsqueeze(D::Minus1)?;
        let lp = log_p
            .gather(&idx, D::Minus1)?
            .squeeze(D::Minus1)?
            .sum(D::Minus1)?;
        let h = (p.mul(&log_p)?.sum(D::Minus1)?.sum(D::Minus1)? * -1.0)?;
        let l =
            ((lp * Tensor::from_slice(w, rows, &dev)?)?.sum_all()? + (h.sum_all()? * c as f64)?)?;
        let grads = l.backward()?;
        Ok((
            grads.get(z).expect("logits").flatten_all()?.to_vec1()?,
            p.flatten_all()?.to_vec1()?,
        ))
    }

    #[test]
    fn gradients_match_candle_autograd_and_finite_differences() -> candle_core::Result<()> {
        let mut rng = Pcg64::seed_from_u64(4);
        let (rows, dims, bins) = (23, 2, 7);
        // Wide logits (range above 1, tau moving) and narrow ones (range below 1).
        for (bound, dz_lb) in [(3.0, Some(-2.5)), (0.3, Some(-2.5)), (3.0, None)] {
            let logits = random(&mut rng, rows * dims * bins, bound);
            let actions: Vec<f32> = (0..rows * dims).map(|i| (i * 5 % bins) as f32).collect();
            let w = random(&mut rng, rows, 1.0);
            let c = 0.3;
            let (mut log_p, mut lp, mut h) =
                (vec![0.0; logits.len()], vec![0.0; rows], vec![0.0; rows]);
            evaluate(&logits, bins, dz_lb, &actions, &mut log_p, &mut lp, &mut h);
            let mut dlogits = vec![0.0; logits.len()];
            backward(&logits, bins, dz_lb, &actions, &log_p, &w, c, &mut dlogits);

            let (want, want_p) =
                candle_reference(&logits, (rows, dims, bins), dz_lb, &actions, &w, c)?;
            let p: Vec<f32> = log_p.iter().map(|l| l.exp()).collect();
            let case = format!("bound {bound}, dz {dz_lb:?}");
            assert_close(&format!("{case}: p"), &p, &want_p, 1e-5);
            assert_close(&format!("{case}: dL/dz vs candle"), &dlogits, &want, 1e-4);
            for i in [0, 3, 40, logits.len() - 1] {
                let fd =
                    central_difference(|z| loss(z, bins, dz_lb, &actions, &w, c), &logits, i, 1e-3);
                assert!(
                    (dlogits[i] as f64 - fd).abs() < 2e-3 * fd.abs().max(0.1),
                    "{case}: z[{i}] {} vs {fd}",
                    dlogits[i]
                );
            }
        }
        Ok(())
    }

    #[test]
    fn smoothing_keeps_every_bin_above_the_floor() {
        let logits = [30.0f32, -30.0, 0.0, 1.0, 2.0];
        let dz = -3.0;
        let (mut log_p, mut lp, mut h) = (vec![0.0; 5], vec![0.0], vec![0.0]);
        evaluate(&logits, 5, Some(dz), &[1.0], &mut log_p, &mut lp, &mut h);
        let floor = gage::min_probability_floor(dz, 5) as f32;
        for l in log_p {
            assert!(l.exp() >= floor * (1.0 - 1e-5), "{} < {floor}", l.exp());
        }
    }
}
