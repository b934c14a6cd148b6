//! `[control.schedule]` and a recipe's `[schedule]` (docs/operations.md): the raw points and
//! their check by `filmcd_core::control::schedule`, one definition for both files.

use serde::Deserialize;

use super::{FieldError, check};

/// `[control.schedule]` (docs/operations.md); no points = no schedule.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawSchedule {
    pub points: Vec<RawSchedulePoint>,
    pub switch_lanes: f64,
}

impl Default for RawSchedule {
    fn default() -> Self {
        Self {
            points: Vec::new(),
            switch_lanes: 0.25,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSchedulePoint {
    pub speed_m_min: f64,
    pub delay: i64,
    pub zone_centre_lanes: Vec<f64>,
}

/// `[control.schedule]` (or a recipe's `[schedule]`, keys under `section`): none without points.
pub(super) fn validate(
    s: &RawSchedule,
    zones: usize,
    lanes: usize,
    section: &str,
) -> Result<Option<filmcd_core::control::ModelSchedule>, FieldError> {
    if s.points.is_empty() {
        return Ok(None);
    }
    let mut points = Vec::with_capacity(s.points.len());
    for (i, p) in s.points.iter().enumerate() {
        let delay =
            check::int_in_range(&format!("{section}.points[{i}].delay"), p.delay, 1, 50)? as usize;
        points.push(filmcd_core::control::SchedulePoint {
            speed_m_min: p.speed_m_min,
            delay,
            zone_centres: p.zone_centre_lanes.clone(),
        });
    }
    use filmcd_core::control::ScheduleError as E;
    filmcd_core::control::ModelSchedule::new(points, zones, lanes, s.switch_lanes)
        .map(Some)
        .map_err(|e| {
            let key = match &e {
                E::TooFew => format!("{section}.points"),
                E::Speed { point, .. } => format!("{section}.points[{point}].speed_m_min"),
                E::Delay { point, .. } => format!("{section}.points[{point}].delay"),
                E::Centres { point, .. } | E::CentreOrder { point, .. } => {
                    format!("{section}.points[{point}].zone_centre_lanes")
                }
                E::SwitchLanes(_) => format!("{section}.switch_lanes"),
            };
            FieldError::new(key, e.to_string())
        })
}
