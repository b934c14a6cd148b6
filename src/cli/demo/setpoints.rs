//! What the runtime actually sent: every control step's zone targets (the `setpoints` topic)
//! and the bolt-writer's sent values, recorded by the demo while the loop is closed, and the
//! figures the HIL simulations assert on them (issue 5: bounds, operating mean, no oscillation
//! between the limits).

use serde::Serialize;

/// A setpoint this close to 0 or 100 % counts as at the bound.
pub const AT_BOUND_PCT: f64 = 1e-6;

/// Recorded setpoints of the closed loop.
#[derive(Debug, Default)]
pub struct SetpointLog {
    /// (process time s, targets of one control step, N).
    steps: Vec<(f64, Vec<f64>)>,
    /// Smallest and largest value the writer reported sent.
    sent_min: f64,
    sent_max: f64,
    sent_seen: bool,
}

/// Figures over the recorded setpoints.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SetpointFigures {
    /// Control steps recorded after the loop was closed.
    pub setpoint_steps: u64,
    /// Smallest and largest setpoint sent after closing (control targets and writer values), %.
    pub setpoint_min_pct: f64,
    pub setpoint_max_pct: f64,
    /// Largest |mean of the automatic zones' targets − operating mean| after settling, %.
    pub mean_deviation_max_pct: f64,
    /// Per zone, steps after settling with a target at 0 or 100 % (within 1e-6).
    pub bound_hits_per_zone: Vec<u64>,
    /// The largest entry of `bound_hits_per_zone`.
    pub bound_hits_max: u64,
    /// Largest change of one zone's target between two consecutive control steps, %.
    pub step_move_max_pct: f64,
}

impl SetpointLog {
    pub fn on_step(&mut self, t_s: f64, targets: &[f64]) {
        self.steps.push((t_s, targets.to_vec()));
    }

    /// Largest change of one zone's target from a step to the next, over the steps taken in
    /// `[from_s, to_s)` (each against the step before it, so a step right after `from_s` counts
    /// against the last one before). NaN if a target is NaN.
    pub fn max_move(&self, from_s: f64, to_s: f64) -> f64 {
        let mut worst: f64 = 0.0;
        for w in self.steps.windows(2) {
            let ((_, prev), (t, u)) = (&w[0], &w[1]);
            if *t < from_s || *t >= to_s {
                continue;
            }
            for (a, b) in prev.iter().zip(u) {
                let d = (b - a).abs();
                worst = if d.is_nan() || worst.is_nan() {
                    f64::NAN
                } else {
                    worst.max(d)
                };
            }
        }
        worst
    }

    pub fn on_sent(&mut self, sent: &[f64]) {
        for &v in sent {
            // NaN must show, not vanish in a min/max.
            if !self.sent_seen || v.is_nan() || v < self.sent_min {
                self.sent_min = v;
            }
            if !self.sent_seen || v.is_nan() || v > self.sent_max {
                self.sent_max = v;
            }
            self.sent_seen = true;
        }
    }

    /// `auto[z]`: zone z is driven by the controller. Steps from `settled_s` on count for the
    /// mean and the bound hits; every step counts for min and max.
    pub fn figures(
        &self,
        auto: &[bool],
        operating_mean_pct: f64,
        settled_s: f64,
    ) -> SetpointFigures {
        let (mut lo, mut hi) = if self.sent_seen {
            (self.sent_min, self.sent_max)
        } else {
            (f64::INFINITY, f64::NEG_INFINITY)
        };
        let mut hits = vec![0u64; auto.len()];
        let mut dev_max: f64 = 0.0;
        for (t, u) in &self.steps {
            for &v in u {
                lo = if v.is_nan() || lo.is_nan() {
                    f64::NAN
                } else {
                    lo.min(v)
                };
                hi = if v.is_nan() || hi.is_nan() {
                    f64::NAN
                } else {
                    hi.max(v)
                };
            }
            if *t < settled_s {
                continue;
            }
            let (mut sum, mut n) = (0.0, 0usize);
            for (z, &v) in u.iter().enumerate() {
                if auto.get(z).copied().unwrap_or(false) {
                    sum += v;
                    n += 1;
                    if v <= AT_BOUND_PCT || v >= 100.0 - AT_BOUND_PCT {
                        hits[z] += 1;
                    }
                }
            }
            if n > 0 {
                let dev = (sum / n as f64 - operating_mean_pct).abs();
                dev_max = if dev.is_nan() || dev_max.is_nan() {
                    f64::NAN
                } else {
                    dev_max.max(dev)
                };
            }
        }
        SetpointFigures {
            step_move_max_pct: self.max_move(f64::NEG_INFINITY, f64::INFINITY),
            setpoint_steps: self.steps.len() as u64,
            setpoint_min_pct: lo,
            setpoint_max_pct: hi,
            mean_deviation_max_pct: dev_max,
            bound_hits_max: hits.iter().copied().max().unwrap_or(0),
            bound_hits_per_zone: hits,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bound_hits_count_only_settled_auto_zones() {
        let mut log = SetpointLog::default();
        log.on_step(10.0, &[0.0, 100.0, 50.0]);
        log.on_step(20.0, &[0.0, 100.0 - 1e-7, 50.0]);
        log.on_step(30.0, &[0.0, 99.0, 0.5]);
        let f = log.figures(&[false, true, true], 50.0, 15.0);
        assert_eq!(f.bound_hits_per_zone, vec![0, 1, 0]);
        assert_eq!(f.bound_hits_max, 1);
        assert_eq!((f.setpoint_min_pct, f.setpoint_max_pct), (0.0, 100.0));
        // Settled steps: means (100 − 1e-7 + 50)/2 and (99 + 0.5)/2; the first is further off.
        assert!((f.mean_deviation_max_pct - (25.0 - 0.5e-7)).abs() < 1e-9);
    }

    #[test]
    fn max_move_takes_the_step_before_the_window_as_reference() {
        let mut log = SetpointLog::default();
        log.on_step(10.0, &[50.0, 50.0]);
        log.on_step(20.0, &[52.0, 49.0]);
        log.on_step(30.0, &[52.5, 45.0]);
        log.on_step(40.0, &[52.0, 45.5]);
        assert_eq!(log.max_move(0.0, f64::INFINITY), 4.0);
        assert_eq!(log.max_move(20.0, 30.0), 2.0);
        assert_eq!(log.max_move(35.0, 50.0), 0.5);
        assert_eq!(log.max_move(50.0, 60.0), 0.0);
    }

    #[test]
    fn a_nan_setpoint_shows_in_min_and_max() {
        let mut log = SetpointLog::default();
        log.on_sent(&[40.0, f64::NAN, 60.0]);
        let f = log.figures(&[true; 3], 50.0, 0.0);
        assert!(f.setpoint_min_pct.is_nan() && f.setpoint_max_pct.is_nan());
        let mut log = SetpointLog::default();
        log.on_step(1.0, &[40.0, f64::NAN, 60.0]);
        let f = log.figures(&[true; 3], 50.0, 0.0);
        assert!(f.setpoint_min_pct.is_nan() && f.mean_deviation_max_pct.is_nan());
    }
}
