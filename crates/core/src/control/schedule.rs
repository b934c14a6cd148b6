//! The speed-scheduled model (docs/operations.md): the controllers' delay d and zone → lane
//! centre table measured at a few line speeds, interpolated at the speed the line PLC reports.
//! A slower line carries the film longer from die to gauge (more traverses of delay) and, on a
//! line whose forward draw is set by the fast-nip speed, necks it in less (the zones' responses
//! move on the gauge's lanes). The rest of the model (gain, width, pole) stays the configured one.

use super::ControlModel;

/// The model's delay and centre table at one line speed.
#[derive(Debug, Clone, PartialEq)]
pub struct SchedulePoint {
    /// Line speed the point was measured at, m/min.
    pub speed_m_min: f64,
    /// Pure delay d, traverses (≥ 1).
    pub delay: usize,
    /// Lane (0-based, fractional, increasing) of each zone's response peak.
    pub zone_centres: Vec<f64>,
}

/// Why a schedule was refused; `point` is 0-based in the order given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScheduleError {
    #[error("needs at least 2 points")]
    TooFew,
    #[error(
        "point {point}: speed must be a positive number of m/min, increasing from point to point, got {speed}"
    )]
    Speed { point: usize, speed: f64 },
    #[error("point {point}: delay must be 1..=50 traverses, got {delay}")]
    Delay { point: usize, delay: usize },
    #[error("point {point}: needs one centre per zone ({zones}), got {got}")]
    Centres {
        point: usize,
        zones: usize,
        got: usize,
    },
    #[error(
        "point {point}: zone centres must be finite, increasing and within the lanes (-0.5..={max}), zone {zone} is not"
    )]
    CentreOrder { point: usize, zone: usize, max: f64 },
    #[error("switch_lanes must be a number in (0, 5] lanes, got {0}")]
    SwitchLanes(f64),
}

/// Points by increasing speed, and how far the interpolated centres must move before the
/// controllers take a new model.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSchedule {
    points: Vec<SchedulePoint>,
    switch_lanes: f64,
}

impl ModelSchedule {
    pub fn new(
        points: Vec<SchedulePoint>,
        zones: usize,
        lanes: usize,
        switch_lanes: f64,
    ) -> Result<Self, ScheduleError> {
        if points.len() < 2 {
            return Err(ScheduleError::TooFew);
        }
        if !(switch_lanes.is_finite() && switch_lanes > 0.0 && switch_lanes <= 5.0) {
            return Err(ScheduleError::SwitchLanes(switch_lanes));
        }
        let max = lanes as f64 - 0.5;
        for (i, p) in points.iter().enumerate() {
            let slower = i.checked_sub(1).map(|j| points[j].speed_m_min);
            if !(p.speed_m_min.is_finite()
                && p.speed_m_min > 0.0
                && slower.is_none_or(|s| p.speed_m_min > s))
            {
                return Err(ScheduleError::Speed {
                    point: i,
                    speed: p.speed_m_min,
                });
            }
            if !(1..=50).contains(&p.delay) {
                return Err(ScheduleError::Delay {
                    point: i,
                    delay: p.delay,
                });
            }
            if p.zone_centres.len() != zones {
                return Err(ScheduleError::Centres {
                    point: i,
                    zones,
                    got: p.zone_centres.len(),
                });
            }
            let mut last = f64::NEG_INFINITY;
            for (z, &c) in p.zone_centres.iter().enumerate() {
                if !(c.is_finite() && c > last && (-0.5..=max).contains(&c)) {
                    return Err(ScheduleError::CentreOrder {
                        point: i,
                        zone: z,
                        max,
                    });
                }
                last = c;
            }
        }
        Ok(Self {
            points,
            switch_lanes,
        })
    }

    pub fn points(&self) -> &[SchedulePoint] {
        &self.points
    }

    pub fn switch_lanes(&self) -> f64 {
        self.switch_lanes
    }

    /// `base` with the delay and centre table at `speed_m_min`: the centres linear in speed
    /// between the two points around it, the delay the nearer point's; beyond the end points,
    /// the end point's (no extrapolation past what was measured). `None` for a speed that is
    /// not a positive number (no signal, a stopped line).
    pub fn model_at(&self, base: &ControlModel, speed_m_min: f64) -> Option<ControlModel> {
        if !(speed_m_min.is_finite() && speed_m_min > 0.0) {
            return None;
        }
        let p = &self.points;
        let upper = p
            .iter()
            .position(|q| q.speed_m_min >= speed_m_min)
            .unwrap_or(p.len() - 1)
            .max(1);
        let (a, b) = (&p[upper - 1], &p[upper]);
        let t = ((speed_m_min - a.speed_m_min) / (b.speed_m_min - a.speed_m_min)).clamp(0.0, 1.0);
        let centres = a
            .zone_centres
            .iter()
            .zip(&b.zone_centres)
            .map(|(x, y)| x + t * (y - x))
            .collect();
        Some(ControlModel {
            delay: if t < 0.5 { a.delay } else { b.delay },
            zone_centres: Some(centres),
            ..base.clone()
        })
    }

    /// Whether `candidate` differs enough from the model in force to switch to it: another
    /// delay, or a centre moved by more than `switch_lanes`.
    pub fn should_switch(&self, current: &ControlModel, candidate: &ControlModel) -> bool {
        current.delay != candidate.delay
            || (0..current.zones.min(candidate.zones)).any(|n| {
                (current.centre_lane(n) - candidate.centre_lane(n)).abs() > self.switch_lanes
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> ControlModel {
        let mut m = ControlModel::thesis_49(0.75, 2);
        m.zones = 3;
        m.lanes = 15;
        m.zone_centres = Some(vec![2.0, 7.0, 12.0]);
        m
    }

    fn schedule() -> ModelSchedule {
        ModelSchedule::new(
            vec![
                SchedulePoint {
                    speed_m_min: 120.0,
                    delay: 3,
                    zone_centres: vec![1.0, 7.0, 13.0],
                },
                SchedulePoint {
                    speed_m_min: 150.0,
                    delay: 2,
                    zone_centres: vec![2.0, 7.0, 12.0],
                },
            ],
            3,
            15,
            0.25,
        )
        .unwrap()
    }

    #[test]
    fn centres_are_linear_in_speed_and_the_delay_is_the_nearer_points() {
        let s = schedule();
        let m = s.model_at(&base(), 127.5).unwrap();
        assert_eq!(m.zone_centres, Some(vec![1.25, 7.0, 12.75]));
        assert_eq!(m.delay, 3);
        let m = s.model_at(&base(), 142.5).unwrap();
        assert_eq!(m.zone_centres, Some(vec![1.75, 7.0, 12.25]));
        assert_eq!(m.delay, 2);
        assert_eq!(
            (m.kp, m.sigma2, m.alpha),
            (base().kp, base().sigma2, base().alpha)
        );
        // Beyond the measured speeds: the end points, never extrapolated.
        assert_eq!(
            s.model_at(&base(), 60.0).unwrap().zone_centres,
            Some(vec![1.0, 7.0, 13.0])
        );
        assert_eq!(
            s.model_at(&base(), 400.0).unwrap().zone_centres,
            Some(vec![2.0, 7.0, 12.0])
        );
        for none in [f64::NAN, 0.0, -1.0, f64::INFINITY] {
            assert_eq!(s.model_at(&base(), none), None, "{none}");
        }
    }

    #[test]
    fn a_switch_needs_another_delay_or_a_centre_moved_past_the_threshold() {
        let s = schedule();
        let at = |v| s.model_at(&base(), v).unwrap();
        assert!(!s.should_switch(&base(), &at(150.0)));
        // 0.2 lane at 144 m/min: within the threshold.
        assert!(!s.should_switch(&base(), &at(144.0)));
        assert!(s.should_switch(&base(), &at(141.0)));
        let mut other_delay = base();
        other_delay.delay = 3;
        assert!(s.should_switch(&base(), &other_delay));
    }

    #[test]
    fn bad_schedules_are_refused_naming_the_point() {
        let ok = schedule().points().to_vec();
        let with = |f: &dyn Fn(&mut Vec<SchedulePoint>)| {
            let mut p = ok.clone();
            f(&mut p);
            ModelSchedule::new(p, 3, 15, 0.25).unwrap_err()
        };
        assert_eq!(with(&|p| p.truncate(1)), ScheduleError::TooFew);
        assert_eq!(
            with(&|p| p[1].speed_m_min = 100.0),
            ScheduleError::Speed {
                point: 1,
                speed: 100.0
            }
        );
        assert_eq!(
            with(&|p| p[0].delay = 0),
            ScheduleError::Delay { point: 0, delay: 0 }
        );
        assert_eq!(
            with(&|p| p[1].zone_centres.pop().map(|_| ()).unwrap_or(())),
            ScheduleError::Centres {
                point: 1,
                zones: 3,
                got: 2
            }
        );
        assert!(matches!(
            with(&|p| p[0].zone_centres[1] = 0.5),
            ScheduleError::CentreOrder {
                point: 0,
                zone: 1,
                ..
            }
        ));
        assert_eq!(
            ModelSchedule::new(ok, 3, 15, 0.0).unwrap_err(),
            ScheduleError::SwitchLanes(0.0)
        );
    }
}
