//! Thresholds from fault-free residuals for a configured false-alarm rate.
//!
//! **Tail model.** With pᵀW = 0 a fault-free residual is a fixed linear filter of the gauge
//! noise and the unknown inputs (Eq. 6.12 without F), so it is modelled as Gaussian: centre
//! the sample mean m, spread the sample standard deviation σ̂. A generator alarms when
//! |r − m| > σ̂ z, z the two-sided Gaussian quantile of the per-test probability α.
//!
//! **Rate.** "At most `alarms` false alarms per generator family in `per_hours` hours": a
//! family (the gauge generators, or the bolt generators) tests n_g generators once per
//! traverse of period T, n = n_g · per_hours · 3600 / T tests in the period, and the
//! Bonferroni split gives each test α = alarms / n, so the expected false alarms of the family
//! are at most `alarms` whatever the correlation between its generators.

use thiserror::Error;

use super::design::{FddDesign, Target, Threshold};
use super::monitor::{FddMonitor, MonitorError};

/// The false-alarm rate to calibrate for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FalseAlarmSpec {
    /// Time between traverses (one residual per generator each), seconds.
    pub traverse_period_s: f64,
    /// False alarms allowed per family …
    pub alarms: f64,
    /// … in this many hours of line time.
    pub per_hours: f64,
}

impl FalseAlarmSpec {
    /// One false alarm per family per 24 h.
    pub fn daily(traverse_period_s: f64) -> Self {
        Self {
            traverse_period_s,
            alarms: 1.0,
            per_hours: 24.0,
        }
    }

    /// α per generator and traverse in a family of `family` generators.
    pub fn per_test_probability(&self, family: usize) -> f64 {
        let tests = family as f64 * self.per_hours * 3600.0 / self.traverse_period_s;
        (self.alarms / tests).min(1.0)
    }

    fn validate(&self) -> Result<(), ThresholdError> {
        for (key, got) in [
            ("traverse_period_s", self.traverse_period_s),
            ("alarms", self.alarms),
            ("per_hours", self.per_hours),
        ] {
            if !(got.is_finite() && got > 0.0) {
                return Err(ThresholdError::Spec { key, got });
            }
        }
        Ok(())
    }
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ThresholdError {
    #[error("fdd.false_alarms.{key}: must be a positive finite number, got {got}")]
    Spec { key: &'static str, got: f64 },
    #[error("fdd calibration: {got} residual series for {expected} generators")]
    Count { expected: usize, got: usize },
    #[error("fdd calibration: generator {generator}: {reason}")]
    Series { generator: usize, reason: String },
}

/// Fewest fault-free residuals a fit is made from.
pub const MIN_SAMPLES: usize = 200;

/// Each generator's residuals over recorded traverses (lane profile and setpoints per traverse,
/// as [`FddMonitor::step`] takes them), from the first full window on: the input of
/// [`calibrate`] when the traverses are fault-free.
pub fn residual_series<'a>(
    design: &FddDesign,
    traverses: impl IntoIterator<Item = (&'a [f64], &'a [f64])>,
) -> Result<Vec<Vec<f64>>, MonitorError> {
    let mut monitor = FddMonitor::new(design);
    let mut series = vec![Vec::new(); design.generators().len()];
    for (y, u) in traverses {
        let r = monitor.step(y, u)?;
        if r.ready {
            for (s, g) in series.iter_mut().zip(&r.generators) {
                s.push(g.value);
            }
        }
    }
    Ok(series)
}

/// One threshold per generator of `design` from its fault-free residual series (in order).
pub fn calibrate(
    design: &FddDesign,
    series: &[Vec<f64>],
    spec: &FalseAlarmSpec,
) -> Result<Vec<Threshold>, ThresholdError> {
    spec.validate()?;
    let gens = design.generators();
    if series.len() != gens.len() {
        return Err(ThresholdError::Count {
            expected: gens.len(),
            got: series.len(),
        });
    }
    let family = |gauge: bool| {
        gens.iter()
            .filter(|g| matches!(g.target, Target::Gauge) == gauge)
            .count()
    };
    let (gauges, bolts) = (family(true), family(false));
    gens.iter()
        .zip(series)
        .enumerate()
        .map(|(generator, (g, r))| {
            let bad = |reason: String| ThresholdError::Series { generator, reason };
            if r.len() < MIN_SAMPLES {
                return Err(bad(format!(
                    "{} residuals, at least {MIN_SAMPLES} needed",
                    r.len()
                )));
            }
            if let Some(i) = r.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!("residual {i} is not finite")));
            }
            let n = r.len() as f64;
            let centre = r.iter().sum::<f64>() / n;
            let sd = (r.iter().map(|v| (v - centre).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            if sd.is_nan() || sd <= 0.0 {
                return Err(bad("the residual does not vary".into()));
            }
            let size = if matches!(g.target, Target::Gauge) {
                gauges
            } else {
                bolts
            };
            let alpha = spec.per_test_probability(size);
            Ok(Threshold {
                centre,
                limit: sd * upper_normal_quantile(alpha / 2.0),
            })
        })
        .collect()
}

/// z with P(X > z) = `tail` for a standard normal X (Acklam's rational approximation,
/// relative error below 1.2e-9), for 0 < tail < 1.
pub fn upper_normal_quantile(tail: f64) -> f64 {
    -normal_quantile(tail.clamp(f64::MIN_POSITIVE, 1.0 - f64::EPSILON))
}

fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    const LOW: f64 = 0.02425;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_quantiles_match_tables() {
        for (tail, z) in [
            (0.025, 1.959_963_985),
            (0.5, 0.0),
            (1e-3, 3.090_232_306),
            (1e-4, 3.719_016_485),
            (1e-6, 4.753_424_309),
            (0.9, -1.281_551_566),
        ] {
            let got = upper_normal_quantile(tail);
            assert!((got - z).abs() < 1e-7, "tail {tail}: {got} vs {z}");
        }
    }

    fn tiny_design(generators: usize) -> FddDesign {
        use crate::fdd::{Bounds, Coordinates, Generator, Indices};
        let g = |i: usize| Generator {
            target: if i == 0 {
                Target::Gauge
            } else {
                Target::Bolt(0)
            },
            p: vec![1.0, 0.0],
            h: vec![0.0, 0.0],
            indices: Indices { j1: 0.1, j2: -1.0 },
            bounds: Bounds {
                eps1: 1.0,
                eps2: -1.0,
            },
            delta: 1.0,
            threshold: None,
        };
        FddDesign::new(
            1,
            1,
            1,
            Coordinates::Lanes,
            vec![0.0],
            vec![0.0],
            (0..generators).map(g).collect(),
            "0".repeat(16),
        )
        .unwrap()
    }

    #[test]
    fn calibration_gives_the_gaussian_limit_and_refuses_bad_series() {
        let d = tiny_design(2);
        let spec = FalseAlarmSpec::daily(20.0);
        // ±1 alternating: mean 0, sample sd just over 1.
        let alt: Vec<f64> = (0..400)
            .map(|k| if k % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let th = calibrate(&d, &[alt.clone(), alt.clone()], &spec).unwrap();
        let sd = (400.0f64 / 399.0).sqrt();
        let z = upper_normal_quantile(spec.per_test_probability(1) / 2.0);
        assert!((th[0].limit - sd * z).abs() < 1e-12 && th[0].centre.abs() < 1e-15);
        let short = vec![0.5; 10];
        assert!(matches!(
            calibrate(&d, &[alt.clone(), short], &spec),
            Err(ThresholdError::Series { generator: 1, .. })
        ));
        let mut nan = alt.clone();
        nan[7] = f64::NAN;
        assert!(matches!(
            calibrate(&d, &[nan, alt.clone()], &spec),
            Err(ThresholdError::Series { generator: 0, .. })
        ));
        let flat = vec![2.0; 300];
        assert!(calibrate(&d, &[flat, alt.clone()], &spec).is_err());
        assert!(matches!(
            calibrate(&d, &[alt], &spec),
            Err(ThresholdError::Count {
                expected: 2,
                got: 1
            })
        ));
    }

    #[test]
    fn the_bonferroni_split_divides_the_rate_over_the_family_and_the_day() {
        let spec = FalseAlarmSpec::daily(20.0);
        // 4320 traverses a day; 49 bolts share one alarm.
        let a = spec.per_test_probability(49);
        assert!((a - 1.0 / (4320.0 * 49.0)).abs() < 1e-15);
        assert!(FalseAlarmSpec::daily(0.0).validate().is_err());
    }
}
