//! GAGE (paper section 3): goal achievement and the flatness floors it sets.

use serde::{Deserialize, Serialize};

/// The moving average of per-episode goal achievement, `g` in [0, 1] (section 3.1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GoalTracker {
    pub g: f64,
    pub lambda: f64,
}

impl GoalTracker {
    /// Starts at g = 0 (algorithms 1 and 2, line 1).
    pub fn new(lambda: f64) -> Self {
        Self { g: 0.0, lambda }
    }

    /// g <- lambda g + (1 - lambda) g_e, clamped to [0, 1] (alg. 1 line 28, alg. 2 line 9).
    pub fn update(&mut self, g_e: f64) {
        if g_e.is_finite() {
            self.g = (self.lambda * self.g + (1.0 - self.lambda) * g_e).clamp(0.0, 1.0);
        }
    }
}

/// How the floors move over a run. GAGE's own is `adaptive`: eqs. 2 and 5 at the tracked
/// goal achievement g. The other two are the controls of the paper's appendix C, which
/// keep the equations and replace g by a position that ignores the agent's success:
/// `constant` holds the floor at its g = 0 value (sigma_LB = sigma0, delta_z,LB =
/// delta_z0) for the whole run, `linear` moves it as if g rose from 0 to 1 evenly over the
/// run's steps (sigma_LB from sigma0 to 0, delta_z,LB from delta_z0 to delta_z1). A
/// difference between `adaptive` and `constant` at the same sigma0 is then what the
/// adaptation itself adds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FloorSchedule {
    #[default]
    Adaptive,
    Constant,
    Linear,
}

impl FloorSchedule {
    /// The value that stands for g in eqs. 2 and 5: g itself, 0, or the fraction of the
    /// run's environment steps done (clamped to [0, 1]).
    pub fn position(self, g: f64, env_steps: u64, total_steps: u64) -> f64 {
        match self {
            FloorSchedule::Adaptive => g,
            FloorSchedule::Constant => 0.0,
            FloorSchedule::Linear => (env_steps as f64 / total_steps.max(1) as f64).min(1.0),
        }
    }
}

/// sigma_LB = -sigma0 g + sigma0 (eq. 2).
pub fn sigma_lb(sigma0: f64, g: f64) -> f64 {
    -sigma0 * g + sigma0
}

/// delta_z,LB = (delta_z1 - delta_z0) g + delta_z0 (eq. 5); negative.
pub fn delta_z_lb(delta_z0: f64, delta_z1: f64, g: f64) -> f64 {
    (delta_z1 - delta_z0) * g + delta_z0
}

/// Temperature of action smoothing (alg. 3, step 3): tau = max(1, delta_z) / |delta_z,LB|,
/// with delta_z the logits' range.
///
/// We follow the paper literally. For a range of at least 1 the smoothed logits z / tau
/// have range exactly |delta_z,LB|: flat (range 4) at g = 0, sharp (range 15) at g = 1, so
/// the network chooses the ranking and shape of its preferences while goal achievement
/// sets how decisive they are. That is the "exploitation" in GAGE, and it is why eq. 6 is
/// needed: z / tau does not change with the logits' scale, so nothing else stops the raw
/// logits from drifting large. Ranges below 1 are scaled by |delta_z,LB| instead (no
/// division by a vanishing range). Either way range(z / tau) <= |delta_z,LB|, which is
/// the floor of section 3.3.
///
/// We tried the other reading, tau = max(1, range / |delta_z,LB|) (flatten only, never
/// sharpen): with the eq. 6 penalty pulling logits towards 0 the policy stayed almost
/// uniform on `cartpole` (entropy 2.25 of ln 11 = 2.40 after 200k steps).
pub fn smoothing_temperature(logit_range: f64, dz_lb: f64) -> f64 {
    logit_range.max(1.0) / dz_lb.abs()
}

/// The guaranteed minimum action probability, e^dz / (e^dz + K - 1) (section 3.3).
pub fn min_probability_floor(dz_lb: f64, bins: usize) -> f64 {
    let e = dz_lb.exp();
    e / (e + (bins as f64 - 1.0))
}

/// Action smoothing of one categorical's logits into probabilities (algorithm 3).
pub fn smoothed_probabilities(logits: &[f64], dz_lb: f64, out: &mut [f64]) {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = logits.iter().copied().fold(f64::INFINITY, f64::min);
    softmax_scaled(logits, smoothing_temperature(max - min, dz_lb), out);
}

/// softmax(z) (eq. 3).
pub fn softmax(logits: &[f64], out: &mut [f64]) {
    softmax_scaled(logits, 1.0, out);
}

/// softmax(z / tau).
fn softmax_scaled(logits: &[f64], tau: f64, out: &mut [f64]) {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut sum = 0.0;
    for (o, z) in out.iter_mut().zip(logits) {
        *o = ((z - max) / tau).exp();
        sum += *o;
    }
    for o in out.iter_mut() {
        *o /= sum;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn tracker_moves_towards_episodes_and_stays_in_unit_interval() {
        let mut t = GoalTracker::new(0.9);
        t.update(1.0);
        assert!((t.g - 0.1).abs() < 1e-12);
        for _ in 0..1000 {
            t.update(5.0);
            assert!((0.0..=1.0).contains(&t.g));
        }
        assert_eq!(t.g, 1.0);
        for _ in 0..1000 {
            t.update(-3.0);
            assert!((0.0..=1.0).contains(&t.g));
        }
        assert_eq!(t.g, 0.0);
        t.update(f64::NAN);
        assert_eq!(t.g, 0.0);
    }

    #[test]
    fn schedules_stand_in_for_g() {
        use FloorSchedule::*;
        for g in [0.0, 0.3, 1.0] {
            assert_eq!(Adaptive.position(g, 500, 1000), g);
            assert_eq!(Constant.position(g, 500, 1000), 0.0);
            assert_eq!(Linear.position(g, 250, 1000), 0.25);
        }
        // The constant floor is eq. 2's g = 0 value throughout; the linear one reaches 0
        // at the last step and stays there if a run overshoots its budget.
        assert_eq!(sigma_lb(0.8, Constant.position(1.0, 999, 1000)), 0.8);
        assert_eq!(sigma_lb(0.8, Linear.position(0.0, 0, 1000)), 0.8);
        assert!((sigma_lb(0.8, Linear.position(0.0, 750, 1000)) - 0.2).abs() < 1e-12);
        assert_eq!(sigma_lb(0.8, Linear.position(0.0, 1200, 1000)), 0.0);
        assert_eq!(
            delta_z_lb(-4.0, -15.0, Constant.position(0.9, 10, 20)),
            -4.0
        );
        assert_eq!(delta_z_lb(-4.0, -15.0, Linear.position(0.0, 20, 20)), -15.0);
        assert_eq!(
            Linear.position(0.0, 5, 0),
            1.0,
            "a zero budget does not divide by 0"
        );
    }

    #[test]
    fn floors_follow_equations_2_and_5() {
        assert_eq!(sigma_lb(0.5, 0.0), 0.5);
        assert_eq!(sigma_lb(0.5, 1.0), 0.0);
        assert!((sigma_lb(0.5, 0.4) - 0.3).abs() < 1e-12);
        assert_eq!(delta_z_lb(-4.0, -15.0, 0.0), -4.0);
        assert_eq!(delta_z_lb(-4.0, -15.0, 1.0), -15.0);
    }

    /// Paper 3.3: min_k p >= e^dz_LB / (e^dz_LB + K - 1) for any logits and any g.
    #[test]
    fn discrete_floor_holds_for_random_logits_and_every_g() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        for bins in [2usize, 3, 11, 21] {
            let mut z = vec![0.0; bins];
            let mut p = vec![0.0; bins];
            for i in 0..2000 {
                let scale = [0.01, 1.0, 10.0, 1000.0][i % 4];
                for v in z.iter_mut() {
                    *v = rng.random_range(-1.0..1.0) * scale;
                }
                for gi in 0..=20 {
                    let g = gi as f64 / 20.0;
                    let dz = delta_z_lb(-4.0, -15.0, g);
                    smoothed_probabilities(&z, dz, &mut p);
                    let floor = min_probability_floor(dz, bins);
                    let min = p.iter().copied().fold(1.0, f64::min);
                    assert!(
                        min >= floor * (1.0 - 1e-9),
                        "bins {bins} g {g}: min p {min} < floor {floor}"
                    );
                    assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
                }
            }
        }
    }

    #[test]
    fn smoothing_sets_the_logit_range_to_the_bound() {
        let mut p = [0.0; 3];
        // Ranges of 8 and of 2 both come out as 4 against a bound of -4 ...
        for z in [[0.0, 3.0, 8.0], [0.0, 0.75, 2.0]] {
            smoothed_probabilities(&z, -4.0, &mut p);
            assert!((p[0] / p[2] - (-4f64).exp()).abs() < 1e-12, "{z:?}: {p:?}");
        }
        // ... and as 15 at g = 1.
        smoothed_probabilities(&[0.0, 3.0, 8.0], delta_z_lb(-4.0, -15.0, 1.0), &mut p);
        assert!((p[0] / p[2] - (-15f64).exp()).abs() < 1e-15);
        // A range below 1 is scaled by |delta_z,LB|: 0.5 becomes 2.
        smoothed_probabilities(&[0.0, 0.5, 0.25], -4.0, &mut p);
        assert!((p[0] / p[1] - (-2f64).exp()).abs() < 1e-12);
    }
}
