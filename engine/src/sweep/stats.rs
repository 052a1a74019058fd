//! The statistics of a sweep's summary, over the seeds of one configuration: a child's
//! final value, mean, sd and median, bootstrap intervals of the mean and the median, and
//! the two-sided test of a configuration against the first.
//!
//! The test is Mann-Whitney U, not Welch's t: sweeps run few seeds (3 to 10), and a
//! final return or goal achievement over seeds is bounded and often bimodal (a seed finds
//! the goal or stays in the trap), so the normality Welch's t leans on at these sizes is
//! not credible. U compares ranks and its p-value is exact for small samples without
//! ties. Its price: with 3 seeds against 3 the smallest two-sided p is 0.1, which the
//! summary must say beside a "no difference".

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// A child's final value of a metric: the mean over the last tenth (at least one) of its
/// logged rows that have a value (early rows may have none: no episode had finished).
/// NaN when no row has one.
pub fn final_value(series: &[f64]) -> f64 {
    let finite = finite_values(series);
    let tail = finite.len().div_ceil(10);
    mean(&finite[finite.len() - tail..])
}

pub fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.iter().sum::<f64>() / xs.len() as f64
}

/// The sample standard deviation (Bessel's correction); 0 for one value.
pub fn sd(xs: &[f64]) -> f64 {
    if xs.len() < 2 {
        return if xs.is_empty() { f64::NAN } else { 0.0 };
    }
    let m = mean(xs);
    (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt()
}

fn finite_values(xs: &[f64]) -> Vec<f64> {
    xs.iter().copied().filter(|x| x.is_finite()).collect()
}

/// The mean of the finite values (NaN when there are none).
pub fn finite_mean(xs: &[f64]) -> f64 {
    mean(&finite_values(xs))
}

/// Mean and sample sd of the finite values (NaN when there are none): a curve's point
/// over seeds, some of which may have no value there yet.
pub fn finite_mean_sd(xs: &[f64]) -> (f64, f64) {
    let finite = finite_values(xs);
    (mean(&finite), sd(&finite))
}

/// Resamples of the bootstrap, and the seed that makes an interval reproducible.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;
pub const BOOTSTRAP_SEED: u64 = 0x5eed_b007;

/// The median (the mean of the middle two for an even count); NaN for no values.
/// Infinite values sort last, so they count as larger than any finite one.
pub fn median(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let mut sorted = xs.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    if n % 2 == 1 {
        sorted[n / 2]
    } else {
        (sorted[n / 2 - 1] + sorted[n / 2]) / 2.0
    }
}

/// The percentile bootstrap 95 % interval of the mean: 10,000 resamples with replacement
/// from a fixed seed, the 2.5th and 97.5th percentiles of their means.
pub fn bootstrap_interval(xs: &[f64]) -> (f64, f64) {
    bootstrap(xs, mean)
}

/// The same interval for the median.
pub fn bootstrap_median_interval(xs: &[f64]) -> (f64, f64) {
    bootstrap(xs, median)
}

fn bootstrap(xs: &[f64], statistic: fn(&[f64]) -> f64) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = Pcg64::seed_from_u64(BOOTSTRAP_SEED);
    let n = xs.len();
    let mut resample = vec![0.0; n];
    let mut values: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            for x in resample.iter_mut() {
                *x = xs[rng.random_range(0..n)];
            }
            statistic(&resample)
        })
        .collect();
    values.sort_by(f64::total_cmp);
    let at = |q: f64| values[((q * (BOOTSTRAP_RESAMPLES - 1) as f64).round()) as usize];
    (at(0.025), at(0.975))
}

/// Mann-Whitney U of `a` against `b`: U_a (the number of pairs where a wins, ties
/// counting a half) and the two-sided p-value, exact when there are no ties and the
/// samples are small (at most 20 each), else the normal approximation with the tie
/// correction and a continuity correction. Infinite values rank beyond every finite one;
/// a NaN, which has no rank, makes both NaN.
pub fn mann_whitney(a: &[f64], b: &[f64]) -> (f64, f64) {
    let (n1, n2) = (a.len(), b.len());
    if n1 == 0 || n2 == 0 || a.iter().chain(b).any(|x| x.is_nan()) {
        return (f64::NAN, f64::NAN);
    }
    let mut u = 0.0;
    let mut ties = false;
    for x in a {
        for y in b {
            if x > y {
                u += 1.0;
            } else if x == y {
                u += 0.5;
                ties = true;
            }
        }
    }
    let p = if !ties && n1 <= 20 && n2 <= 20 {
        exact_p(u as usize, n1, n2)
    } else {
        normal_p(u, a, b)
    };
    (u, p.min(1.0))
}

/// 2 min(P(U <= u), P(U >= u)) under the null, from the counts of rank arrangements:
/// c(n1, n2, u) = c(n1 - 1, n2, u - n2) + c(n1, n2 - 1, u).
fn exact_p(u: usize, n1: usize, n2: usize) -> f64 {
    let max = n1 * n2;
    // counts[i][j][k]: arrangements of i a's and j b's with U = k (f64: C(40, 20) ~ 1.4e11)
    let mut counts = vec![vec![vec![0.0f64; max + 1]; n2 + 1]; n1 + 1];
    for i in 0..=n1 {
        for j in 0..=n2 {
            if i == 0 || j == 0 {
                counts[i][j][0] = 1.0;
                continue;
            }
            for k in 0..=i * j {
                let with_a_last = if k >= j { counts[i - 1][j][k - j] } else { 0.0 };
                counts[i][j][k] = with_a_last + counts[i][j - 1][k];
            }
        }
    }
    let c = &counts[n1][n2];
    let total: f64 = c.iter().sum();
    let below: f64 = c[..=u].iter().sum();
    let above: f64 = c[u..].iter().sum();
    2.0 * below.min(above) / total
}

fn normal_p(u: f64, a: &[f64], b: &[f64]) -> f64 {
    let (n1, n2) = (a.len() as f64, b.len() as f64);
    let n = n1 + n2;
    let mut all: Vec<f64> = a.iter().chain(b).copied().collect();
    all.sort_by(f64::total_cmp);
    let mut tie_term = 0.0;
    let mut i = 0;
    while i < all.len() {
        let j = all[i..].iter().take_while(|&&x| x == all[i]).count();
        let t = j as f64;
        tie_term += t * t * t - t;
        i += j;
    }
    let var = n1 * n2 / 12.0 * ((n + 1.0) - tie_term / (n * (n - 1.0)));
    if var <= 0.0 {
        return 1.0;
    }
    let z = ((u - n1 * n2 / 2.0).abs() - 0.5).max(0.0) / var.sqrt();
    2.0 * (1.0 - standard_normal_cdf(z))
}

/// Phi(z) from erf by Abramowitz and Stegun 7.1.26 (absolute error below 1.5e-7).
fn standard_normal_cdf(z: f64) -> f64 {
    let x = z / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-x * x).exp();
    0.5 * (1.0 + erf.copysign(x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn final_value_is_the_mean_of_the_last_tenth() {
        let series: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(final_value(&series), 19.5);
        assert_eq!(final_value(&[3.0]), 3.0);
        assert_eq!(final_value(&[1.0, 2.0, f64::NAN]), 2.0);
        assert!(final_value(&[f64::NAN]).is_nan());
        let mut gaps = vec![f64::NAN; 15];
        gaps.push(4.0);
        assert_eq!(final_value(&gaps), 4.0, "rows without a value are skipped");
    }

    #[test]
    fn mean_sd_and_a_reproducible_interval() {
        let xs = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(mean(&xs), 2.5);
        assert!((sd(&xs) - 1.290_994_448_7).abs() < 1e-9);
        let (lo, hi) = bootstrap_interval(&xs);
        assert!(lo < 2.5 && hi > 2.5 && lo >= 1.0 && hi <= 4.0, "{lo} {hi}");
        assert_eq!(bootstrap_interval(&xs), (lo, hi), "a fixed resampling seed");
        assert_eq!(bootstrap_interval(&[2.0]), (2.0, 2.0));
    }

    /// Known values: 3 against 3 fully separated is the smallest two-sided p, 2/20; the
    /// exact p of U = 3 for 4 vs 4 is 2 * 7/70 (scipy.stats.mannwhitneyu, method "exact").
    #[test]
    fn mann_whitney_matches_its_tables() {
        let (u, p) = mann_whitney(&[4.0, 5.0, 6.0], &[1.0, 2.0, 3.0]);
        assert_eq!(u, 9.0);
        assert!((p - 0.1).abs() < 1e-12, "{p}");
        let (u, p) = mann_whitney(&[1.0, 2.0, 4.0, 6.0], &[3.0, 5.0, 7.0, 8.0]);
        assert_eq!(u, 3.0);
        assert!((p - 14.0 / 70.0).abs() < 1e-12, "{p}");
        let (_, same) = mann_whitney(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]);
        assert!((same - 1.0).abs() < 1e-6, "{same}");
        // Large separated samples through the normal approximation (ties present).
        let a: Vec<f64> = (0..30).map(|i| (i / 2) as f64 + 100.0).collect();
        let b: Vec<f64> = (0..30).map(|i| (i / 2) as f64).collect();
        let (_, p) = mann_whitney(&a, &b);
        assert!(p < 1e-9, "{p}");
        assert!((standard_normal_cdf(1.959_964) - 0.975).abs() < 1e-6);
        // Never-reached seeds (infinite) rank last, with ties; a NaN has no rank.
        let inf = f64::INFINITY;
        let (u, _) = mann_whitney(&[1.0, inf, inf], &[2.0, inf]);
        assert_eq!(u, 1.0 + 0.5 + 1.0 + 0.5);
        assert!(mann_whitney(&[f64::NAN, 1.0], &[2.0, 2.0]).1.is_nan());
        assert_eq!(median(&[3.0, inf, 1.0]), 3.0);
        assert_eq!(median(&[1.0, inf]), inf);
    }
}
