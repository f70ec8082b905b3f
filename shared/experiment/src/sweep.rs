//! Statistics across the runs of a sweep: for a figure, its mean, sample standard deviation and
//! 95 % confidence interval of the mean (Student's t); for a yes/no outcome (a grasp), its rate
//! and Wilson's 95 % score interval, which stays inside [0, 1] and is honest at 0/N and N/N
//! where the normal approximation claims certainty.

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

/// A figure over the runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FigureStats {
    pub n: usize,
    pub mean: f64,
    /// Sample standard deviation (n − 1); 0 for one run.
    pub std: f64,
    /// 95 % confidence interval of the mean; `null` below two runs.
    pub ci95: Option<[f64; 2]>,
}

/// A yes/no outcome over the runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RateStats {
    pub n: usize,
    pub successes: usize,
    pub rate: f64,
    /// Wilson score interval, 95 %.
    pub ci95: [f64; 2],
}

/// The two-sided 95 % quantile of Student's t with `dof` degrees of freedom.
pub fn t_975(dof: usize) -> f64 {
    StudentsT::new(0.0, 1.0, dof as f64)
        .map(|t| t.inverse_cdf(0.975))
        .unwrap_or(f64::NAN)
}

/// Mean, standard deviation and 95 % interval of `x` (finite values only; None if none).
pub fn figure_stats(x: &[f64]) -> Option<FigureStats> {
    let v: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
    let n = v.len();
    if n == 0 {
        return None;
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return Some(FigureStats {
            n,
            mean,
            std: 0.0,
            ci95: None,
        });
    }
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let std = var.sqrt();
    let half = t_975(n - 1) * std / (n as f64).sqrt();
    Some(FigureStats {
        n,
        mean,
        std,
        ci95: Some([mean - half, mean + half]),
    })
}

/// Rate and Wilson 95 % interval of `successes` out of `n` (None for n = 0).
pub fn rate_stats(successes: usize, n: usize) -> Option<RateStats> {
    if n == 0 || successes > n {
        return None;
    }
    let z = 1.959_963_984_540_054_f64; // the normal's 97.5 % quantile
    let nf = n as f64;
    let p = successes as f64 / nf;
    let denom = 1.0 + z * z / nf;
    let centre = (p + z * z / (2.0 * nf)) / denom;
    let half = z * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt() / denom;
    Some(RateStats {
        n,
        successes,
        rate: p,
        ci95: [(centre - half).max(0.0), (centre + half).min(1.0)],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_match_the_tables() {
        // Student's t, two-sided 95 %: 12.706 (1 dof), 2.262 (9), 1.984 (99).
        assert!((t_975(1) - 12.7062).abs() < 1e-3);
        assert!((t_975(9) - 2.26216).abs() < 1e-4);
        assert!((t_975(99) - 1.98422).abs() < 1e-4);
    }

    #[test]
    fn figure_stats_of_a_small_sample() {
        let s = figure_stats(&[1.0, 2.0, 3.0, 4.0, f64::NAN]).unwrap();
        assert_eq!(s.n, 4);
        assert!((s.mean - 2.5).abs() < 1e-12);
        assert!((s.std - 1.290_994_448_735_805_6).abs() < 1e-12);
        // 2.5 ± 3.182446 · 1.290994 / 2
        let [lo, hi] = s.ci95.unwrap();
        assert!((hi - 2.5 - 2.054_260).abs() < 1e-5, "{hi}");
        assert!((2.5 - lo - 2.054_260).abs() < 1e-5, "{lo}");
        assert_eq!(figure_stats(&[7.0]).unwrap().ci95, None);
        assert!(figure_stats(&[]).is_none());
    }

    #[test]
    fn wilson_intervals_stay_inside_zero_one_and_are_honest_at_the_edges() {
        // 0/10: [0, 0.2775]; 10/10: [0.7225, 1]; 5/10: [0.2366, 0.7634] (Wilson 1927).
        let z = rate_stats(0, 10).unwrap();
        assert_eq!(z.ci95[0], 0.0);
        assert!((z.ci95[1] - 0.27753).abs() < 1e-4, "{:?}", z.ci95);
        let a = rate_stats(10, 10).unwrap();
        assert!(
            (a.ci95[0] - 0.72247).abs() < 1e-4 && (a.ci95[1] - 1.0).abs() < 1e-12,
            "{:?}",
            a.ci95
        );
        let h = rate_stats(5, 10).unwrap();
        assert!((h.ci95[0] - 0.23659).abs() < 1e-4 && (h.ci95[1] - 0.76341).abs() < 1e-4);
        assert!(rate_stats(0, 0).is_none());
    }
}
