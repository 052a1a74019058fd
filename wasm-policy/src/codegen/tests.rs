//! The generated code against plain-Rust references, run in the real sandbox.

use super::*;
use crate::host::{Host, HostConfig, Mode, Session};
use crate::model::{Activation, Dense, Normalization, Smoothing};
use crate::native::NativeNetwork;

/// SplitMix64 for test data (the crate has no rand dependency).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [-1, 1).
    fn uniform(&mut self) -> f32 {
        (self.next() >> 40) as f32 / 8_388_608.0 - 1.0
    }
}

fn dense(rng: &mut Rng, inputs: usize, outputs: usize, scale: f32) -> Dense {
    let bound = scale / (inputs as f32).sqrt();
    Dense {
        inputs,
        outputs,
        weight: (0..inputs * outputs)
            .map(|_| rng.uniform() * bound)
            .collect(),
        bias: (0..outputs).map(|_| rng.uniform() * bound).collect(),
    }
}

/// A random policy; the last layer is scaled by `last_scale`.
fn model(
    head: Head,
    obs_dim: usize,
    action_dim: usize,
    hidden: &[usize],
    activation: Activation,
    last_scale: f32,
    seed: u64,
) -> PolicyModel {
    let mut rng = Rng(seed);
    let mut m = PolicyModel {
        obs_dim,
        action_dim,
        normalization: Some(Normalization {
            mean: (0..obs_dim).map(|_| rng.uniform() as f64).collect(),
            denom: (0..obs_dim)
                .map(|_| 0.5 + rng.uniform().abs() as f64)
                .collect(),
        }),
        layers: vec![],
        activation,
        head,
        action_bounds: (0..action_dim)
            .map(|j| (-1.0 - j as f32, 2.0 + 0.5 * j as f32))
            .collect(),
        g: 0.0,
    };
    let mut sizes = vec![obs_dim];
    sizes.extend_from_slice(hidden);
    sizes.push(m.head_outputs());
    let last = sizes.len() - 2;
    m.layers = sizes
        .windows(2)
        .enumerate()
        .map(|(i, w)| {
            dense(
                &mut rng,
                w[0],
                w[1],
                if i == last { last_scale } else { 1.0 },
            )
        })
        .collect();
    m
}

fn metadata(m: &PolicyModel) -> Metadata {
    Metadata::bare("test", "ppo", m.g)
}

fn session(m: &PolicyModel) -> Session {
    let bytes = compile(m, &metadata(m)).expect("compiles");
    let host = Host::new(HostConfig::default()).expect("engine");
    host.load(&bytes)
        .expect("loads")
        .instantiate()
        .expect("instantiates")
}

fn reference_output(m: &PolicyModel, obs: &[f32]) -> Vec<f32> {
    NativeNetwork::new(m).forward(obs).to_vec()
}

/// The deterministic action in policy units.
fn reference_action(m: &PolicyModel, obs: &[f32]) -> Vec<f32> {
    let out = reference_output(m, obs);
    match &m.head {
        Head::Gaussian { .. } => out,
        Head::Squashed { .. } => out[..m.action_dim].iter().map(|v| v.tanh()).collect(),
        Head::Categorical { bins, .. } => out
            .chunks(*bins)
            .map(|z| {
                let best = (0..z.len()).fold(0, |b, k| if z[k] > z[b] { k } else { b });
                -1.0 + 2.0 * best as f32 / (*bins as f32 - 1.0)
            })
            .collect(),
    }
}

fn to_policy_units(m: &PolicyModel, a: &[f32]) -> Vec<f32> {
    a.iter()
        .zip(&m.action_bounds)
        .map(|(&v, &(lo, hi))| 2.0 * (v - lo) / (hi - lo) - 1.0)
        .collect()
}

fn random_obs(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| 3.0 * rng.uniform()).collect()
}

fn heads() -> Vec<(&'static str, PolicyModel)> {
    vec![
        (
            "gaussian elu 60-64-64-8",
            model(
                Head::Gaussian {
                    sigma: vec![0.5; 8],
                    sigma0: 0.5,
                },
                60,
                8,
                &[64, 64],
                Activation::Elu,
                1.0,
                1,
            ),
        ),
        (
            "squashed relu 11-37-3",
            model(
                Head::Squashed {
                    sigma0: 1.0,
                    log_std_min: -20.0,
                    log_std_max: 2.0,
                },
                11,
                3,
                &[37],
                Activation::Relu,
                1.0,
                2,
            ),
        ),
        (
            "categorical tanh 5-30-2x11",
            model(
                Head::Categorical {
                    bins: 11,
                    smoothing: Some(Smoothing {
                        delta_z0: -4.0,
                        delta_z1: -15.0,
                    }),
                },
                5,
                2,
                &[30, 18],
                Activation::Tanh,
                4.0,
                3,
            ),
        ),
    ]
}

#[test]
fn deterministic_actions_match_a_plain_rust_forward_for_every_head() {
    let mut rng = Rng(11);
    for (name, m) in heads() {
        let mut s = session(&m);
        for _ in 0..200 {
            let obs = random_obs(&mut rng, m.obs_dim);
            let got = to_policy_units(&m, &s.act(&obs, Mode::Deterministic).unwrap());
            let want = reference_action(&m, &obs);
            for (g, w) in got.iter().zip(&want) {
                let w = w.clamp(-1.0, 1.0);
                assert!((g - w).abs() <= 1e-5, "{name}: {got:?} vs {want:?}");
            }
        }
    }
}

/// Empirical standard deviation of action dimension `j` over `n` samples, in policy units.
fn sample_std(
    s: &mut Session,
    m: &PolicyModel,
    obs: &[f32],
    n: usize,
    pre: fn(f32) -> f32,
) -> Vec<f32> {
    let samples: Vec<Vec<f64>> = (0..n)
        .map(|_| {
            let a = to_policy_units(m, &s.act(obs, Mode::Stochastic).unwrap());
            a.into_iter().map(|v| pre(v) as f64).collect()
        })
        .collect();
    (0..m.action_dim)
        .map(|j| {
            let mean = samples.iter().map(|a| a[j]).sum::<f64>() / n as f64;
            let var = samples.iter().map(|a| (a[j] - mean).powi(2)).sum::<f64>() / n as f64;
            var.sqrt() as f32
        })
        .collect()
}

#[test]
fn gaussian_samples_have_at_least_the_floor_and_it_follows_g() {
    // A small learned sigma (0.05) and a near-zero mean: the floor sigma0 (1 - g) decides.
    let mut m = model(
        Head::Gaussian {
            sigma: vec![0.05; 2],
            sigma0: 0.5,
        },
        4,
        2,
        &[16],
        Activation::Elu,
        0.01,
        5,
    );
    m.g = 0.4;
    let mut s = session(&m);
    s.seed(3).unwrap();
    let obs = [0.1, -0.2, 0.3, 0.0];
    for (g, sigma) in [(0.4, 0.3), (0.8, 0.1), (1.0, 0.05)] {
        s.set_goal_achievement(g).unwrap();
        for std in sample_std(&mut s, &m, &obs, 20_000, |v| v) {
            // the floor holds, and the sampler uses exactly max(sigma, floor)
            assert!(
                std >= 0.97 * sigma && std <= 1.03 * sigma,
                "g {g}: std {std} vs {sigma}"
            );
        }
    }
}

#[test]
fn squashed_samples_have_at_least_the_floor_before_the_tanh() {
    let mut m = model(
        Head::Squashed {
            sigma0: 1.0,
            log_std_min: -20.0,
            log_std_max: 2.0,
        },
        3,
        2,
        &[8],
        Activation::Relu,
        0.01,
        6,
    );
    // log sigma head at -5: the learned sigma (0.007) is far below the floor.
    let last = m.layers.last_mut().unwrap();
    last.bias[2] = -5.0;
    last.bias[3] = -5.0;
    m.g = 0.7;
    let mut s = session(&m);
    s.seed(4).unwrap();
    let floor = 1.0 * (1.0 - 0.7);
    for std in sample_std(&mut s, &m, &[0.5, 0.5, -1.0], 20_000, f32::atanh) {
        assert!(
            std >= 0.97 * floor && std <= 1.03 * floor,
            "std {std} vs {floor}"
        );
    }
}

/// Algorithm 3's probabilities for one categorical, in f64.
fn smoothed(z: &[f32], dz_lb: f64) -> Vec<f64> {
    let max = z.iter().copied().fold(f32::MIN, f32::max) as f64;
    let min = z.iter().copied().fold(f32::MAX, f32::min) as f64;
    let tau = (max - min).max(1.0) / dz_lb.abs();
    let e: Vec<f64> = z.iter().map(|&v| ((v as f64 - max) / tau).exp()).collect();
    let sum: f64 = e.iter().sum();
    e.iter().map(|v| v / sum).collect()
}

#[test]
fn categorical_sample_frequencies_respect_the_floor_of_section_3_3() {
    let bins = 11;
    let mut m = model(
        Head::Categorical {
            bins,
            smoothing: Some(Smoothing {
                delta_z0: -4.0,
                delta_z1: -15.0,
            }),
        },
        3,
        1,
        &[8],
        Activation::Elu,
        0.001,
        7,
    );
    // One bin far below ten equal ones: smoothing leaves it exactly at the guaranteed
    // minimum, e^dz / (e^dz + K - 1).
    let last = m.layers.last_mut().unwrap();
    for (k, b) in last.bias.iter_mut().enumerate() {
        *b = if k == 3 { -10.0 } else { 2.0 };
    }
    m.g = 0.2;
    let mut s = session(&m);
    s.seed(5).unwrap();
    let obs = [0.0, 0.1, 0.2];
    let dz_lb: f64 = -4.0 + (-15.0 + 4.0) * 0.2;
    let floor = dz_lb.exp() / (dz_lb.exp() + (bins as f64 - 1.0));
    let p = smoothed(&reference_output(&m, &obs), dz_lb);
    let n = 200_000;
    let mut counts = vec![0usize; bins];
    for _ in 0..n {
        let a = to_policy_units(&m, &s.act(&obs, Mode::Stochastic).unwrap())[0];
        counts[((a + 1.0) / 2.0 * (bins as f32 - 1.0)).round() as usize] += 1;
    }
    for k in 0..bins {
        let freq = counts[k] as f64 / n as f64;
        let sd = (p[k] * (1.0 - p[k]) / n as f64).sqrt();
        assert!(
            (freq - p[k]).abs() <= 5.0 * sd,
            "bin {k}: {freq} vs {}",
            p[k]
        );
        assert!(
            freq >= floor - 5.0 * sd,
            "bin {k}: {freq} below the floor {floor}"
        );
    }
    assert!(
        (p[3] - floor).abs() < 0.02 * floor,
        "the test must sit at the floor"
    );
}

#[test]
fn the_same_seed_gives_the_same_stochastic_actions() {
    for (name, m) in heads() {
        let mut s = session(&m);
        let mut rng = Rng(9);
        let obs: Vec<Vec<f32>> = (0..50).map(|_| random_obs(&mut rng, m.obs_dim)).collect();
        let mut run = |seed| {
            s.seed(seed).unwrap();
            obs.iter()
                .map(|o| s.act(o, Mode::Stochastic).unwrap())
                .collect::<Vec<_>>()
        };
        let (a, b, c) = (run(7), run(7), run(8));
        assert_eq!(a, b, "{name}");
        assert_ne!(a, c, "{name}");
    }
}

#[test]
fn bad_modes_and_non_finite_observations_are_errors() {
    let (_, m) = heads().remove(0);
    let bytes = compile(&m, &metadata(&m)).unwrap();
    let host = Host::new(HostConfig::default()).unwrap();
    let mut s = host.load(&bytes).unwrap().instantiate().unwrap();
    let mut obs = vec![0.0; m.obs_dim];
    obs[5] = f32::NAN;
    assert!(matches!(
        s.act(&obs, Mode::Deterministic),
        Err(crate::HostError::Act {
            code: abi::ERR_NON_FINITE_OBSERVATION,
            ..
        })
    ));
    obs[5] = f32::INFINITY;
    assert!(s.act(&obs, Mode::Stochastic).is_err());
    assert!(matches!(
        s.act(&obs[1..], Mode::Deterministic),
        Err(crate::HostError::ObservationSize { .. })
    ));
}

#[test]
fn the_module_is_small_imports_nothing_has_fixed_memory_and_carries_metadata() {
    let (_, m) = heads().remove(0);
    let meta = metadata(&m);
    let bytes = compile(&m, &meta).unwrap();
    assert!(bytes.len() < 100_000, "{} bytes", bytes.len());
    let mut imports = 0;
    for payload in wasmparser::Parser::new(0).parse_all(&bytes) {
        match payload.unwrap() {
            wasmparser::Payload::ImportSection(r) => imports += r.count(),
            wasmparser::Payload::MemorySection(r) => {
                for mem in r {
                    let mem = mem.unwrap();
                    assert_eq!(Some(mem.initial), mem.maximum);
                }
            }
            _ => {}
        }
    }
    assert_eq!(imports, 0);
    assert_eq!(crate::host::read_metadata(&bytes).unwrap(), Some(meta));
}

/// Distance in representable f32 values.
fn ulps(a: f32, b: f32) -> u64 {
    let key = |x: f32| {
        let i = x.to_bits() as i32;
        if i < 0 {
            i64::from(i32::MIN) - i64::from(i)
        } else {
            i64::from(i)
        }
    };
    (key(a) - key(b)).unsigned_abs()
}

#[test]
fn exp_tanh_and_ln_are_within_one_ulp_over_their_whole_range() {
    let engine = wasmtime::Engine::default();
    let module = wasmtime::Module::from_binary(&engine, &math::test_module()).unwrap();
    let mut store = wasmtime::Store::new(&engine, ());
    let instance = wasmtime::Instance::new(&mut store, &module, &[]).unwrap();
    type F = fn(f64) -> f64;
    let cases: [(&str, F); 3] = [("exp", f64::exp), ("tanh", f64::tanh), ("ln", f64::ln)];
    for (name, reference) in cases {
        let f = instance
            .get_typed_func::<f32, f32>(&mut store, name)
            .unwrap();
        let mut worst = (0u64, 0.0f32);
        // Every 509th bit pattern: ~8.4 million values of both signs, subnormals and
        // infinities included.
        for bits in (0..=u32::MAX)
            .step_by(509)
            .chain([0x7f80_0000, 0xff80_0000, 1])
        {
            let x = f32::from_bits(bits);
            let want = reference(x as f64) as f32;
            let got = f.call(&mut store, x).unwrap();
            if want.is_nan() {
                assert!(got.is_nan(), "{name}({x:e}) = {got:e}, want NaN");
                continue;
            }
            let d = ulps(got, want);
            if d > worst.0 {
                worst = (d, x);
            }
        }
        eprintln!("{name}: worst {} ulp at {:e}", worst.0, worst.1);
        assert!(worst.0 <= 1, "{name}: {} ulp at {:e}", worst.0, worst.1);
    }
}
