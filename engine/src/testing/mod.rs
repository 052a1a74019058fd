//! Helpers the unit tests share: random data, the two ways a hand-written gradient is
//! checked (against a reference to a tolerance, and against a difference quotient), and
//! the candle MLP and Adam that PPO and SAC trained with before `nn`, kept as references.

pub mod candle_adam;
pub mod candle_mlp;
pub mod models;

use rand::Rng;
use rand_pcg::Pcg64;

/// `n` values drawn from U(-bound, bound).
pub fn random(rng: &mut Pcg64, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}

/// max |got - want| <= tol max |want|: relative to the tensor's scale.
pub fn assert_close(what: &str, got: &[f32], want: &[f32], tol: f32) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let scale = want.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    let err = got
        .iter()
        .zip(want)
        .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        err <= tol * scale,
        "{what}: max error {err:e} against scale {scale:e}"
    );
}

/// (f(v + h e_i) - f(v - h e_i)) / 2h, with the steps as they are stored in f32.
pub fn central_difference(mut f: impl FnMut(&[f32]) -> f64, v: &[f32], i: usize, h: f32) -> f64 {
    let mut moved = v.to_vec();
    moved[i] = v[i] + h;
    let (up, up_step) = (f(&moved), moved[i] - v[i]);
    moved[i] = v[i] - h;
    let (down, down_step) = (f(&moved), v[i] - moved[i]);
    (up - down) / (up_step + down_step) as f64
}
