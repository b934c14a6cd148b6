//! The truth log: the HIL contract between the plant (`filmcd-plant --truth-log`) and whoever
//! judges the loop by it (`filmcd demo`, the HIL tests). JSON lines: one [`TruthHeader`], then a
//! [`TruthRecord`] every half traverse.
//!
//! The header carries what the plant knows and the runtime must not: the CD disturbance the
//! actuators have to cancel, and the plant's own steady-state response where it has a closed
//! form or, for the first-principles line, found by finite differences of its own steady state,
//! so that the best reachable profile is computed from the plant's truth and not from a model
//! of it.

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

/// Version of the log's format; a reader refuses any other.
pub const TRUTH_VERSION: u32 = 2;

/// The log's first line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruthHeader {
    pub version: u32,
    /// Actuator zones N.
    pub zones: usize,
    /// Measurement lanes M.
    pub lanes: usize,
    /// Heater output at which the sheet shows `disturbance_pct` alone (u_ref), %.
    pub reference_pct: f64,
    /// The CD disturbance per lane, % of mean thickness (zero mean): what the actuators would
    /// have to cancel.
    pub disturbance_pct: Vec<f64>,
    pub response: TrueResponse,
}

/// The plant's steady-state response to the heater outputs u (one per zone, %).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TrueResponse {
    /// y = kp · Gr · (u − u_ref), % of mean per lane: the Gaussian G of thesis Eq. 4.2 of width
    /// σ² around each zone's centre lane, each column's mean removed (Eq. 4.4).
    DieResponse {
        kp: f64,
        /// Lanes².
        sigma2: f64,
        /// The straight zone → lane line (see `response::SpatialResponse`).
        lanes_per_zone: f64,
        centre_offset: f64,
        /// Lane (0-based, fractional) at which each zone peaks, neck-in included.
        zone_centres: Vec<f64>,
    },
    /// y = Σ_j gain_j · (u_j − u_ref), % of mean per lane: the line's steady-state response
    /// measured on the line model itself by central finite differences (±`step_pct` on one zone
    /// at a time, every other zone at u_ref, the line settled each time) around the reference
    /// outputs, under the inputs the plant started with (the first-principles line).
    SteadyState {
        /// The step of the differences, % of heater output.
        step_pct: f64,
        /// One column per zone (N), each one value per lane (M): % of mean per % of output.
        gain: Vec<Vec<f64>>,
        /// Lane (0-based, fractional) at which each zone's column peaks.
        zone_centres: Vec<f64>,
    },
    /// No response known: a judge has to use a model of its own.
    NoClosedForm,
}

/// A line after the header: the true profile at the gauge and the heater outputs applied.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruthRecord<'a> {
    /// Process time, s.
    pub t_s: f64,
    /// Thickness per lane, % off the mean across the lanes.
    pub lane_pct: Cow<'a, [f64]>,
    /// Heater output applied per zone, %.
    pub applied_pct: Cow<'a, [f64]>,
}

/// Why a truth header was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TruthError {
    #[error("version: this reader knows version {TRUTH_VERSION}, the log is version {0}")]
    Version(u32),
    #[error("{key}: expected {expected} values, got {got}")]
    Length {
        key: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("{key}: must be {expected}, got {got}")]
    Value {
        key: &'static str,
        expected: &'static str,
        got: f64,
    },
}

impl TruthHeader {
    /// Checks the version, the lengths against `zones` and `lanes`, and that every number is
    /// finite (and kp, σ² positive).
    pub fn validate(&self) -> Result<(), TruthError> {
        if self.version != TRUTH_VERSION {
            return Err(TruthError::Version(self.version));
        }
        let length = |key, expected, got| {
            if expected == got {
                Ok(())
            } else {
                Err(TruthError::Length { key, expected, got })
            }
        };
        let value = |key, expected, got: f64, ok: bool| {
            if ok && got.is_finite() {
                Ok(())
            } else {
                Err(TruthError::Value { key, expected, got })
            }
        };
        length("disturbance_pct", self.lanes, self.disturbance_pct.len())?;
        for &d in &self.disturbance_pct {
            value("disturbance_pct", "finite", d, true)?;
        }
        value("reference_pct", "in 0..=100", self.reference_pct, {
            (0.0..=100.0).contains(&self.reference_pct)
        })?;
        if let TrueResponse::DieResponse {
            kp,
            sigma2,
            lanes_per_zone,
            centre_offset,
            zone_centres,
        } = &self.response
        {
            value("response.kp", "positive", *kp, *kp > 0.0)?;
            value("response.sigma2", "positive", *sigma2, *sigma2 > 0.0)?;
            value(
                "response.lanes_per_zone",
                "positive",
                *lanes_per_zone,
                *lanes_per_zone > 0.0,
            )?;
            value("response.centre_offset", "finite", *centre_offset, true)?;
            length("response.zone_centres", self.zones, zone_centres.len())?;
            for &c in zone_centres {
                value("response.zone_centres", "finite", c, true)?;
            }
        }
        if let TrueResponse::SteadyState {
            step_pct,
            gain,
            zone_centres,
        } = &self.response
        {
            value("response.step_pct", "positive", *step_pct, *step_pct > 0.0)?;
            length("response.gain", self.zones, gain.len())?;
            for column in gain {
                length("response.gain[]", self.lanes, column.len())?;
                for &g in column {
                    value("response.gain", "finite", g, true)?;
                }
            }
            length("response.zone_centres", self.zones, zone_centres.len())?;
            for &c in zone_centres {
                value("response.zone_centres", "finite", c, true)?;
            }
        }
        Ok(())
    }
}

/// The plant's timing against wall time, as it writes it to its status file
/// (`filmcd-plant --status-file`) and the demo's summary reports it: a plant that cannot step
/// at its time scale falls behind, and its line then runs slower than the runtime's clock.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantTiming {
    pub ticks: u64,
    /// Ticks that started more than the plant's lateness threshold behind their due time.
    pub late_ticks: u64,
    /// Largest lag seen, ms.
    pub max_lag_ms: f64,
    /// Lag at the last tick, ms.
    pub lag_ms: f64,
    /// Process seconds stepped (the line model's clock).
    pub process_s: f64,
}

impl PlantTiming {
    /// Whether the plant ever fell behind wall time by more than its threshold.
    pub fn fell_behind(&self) -> bool {
        self.late_ticks > 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> TruthHeader {
        TruthHeader {
            version: TRUTH_VERSION,
            zones: 2,
            lanes: 4,
            reference_pct: 50.0,
            disturbance_pct: vec![0.5, -0.5, 0.25, -0.25],
            response: TrueResponse::DieResponse {
                kp: 0.15,
                sigma2: 5.5,
                lanes_per_zone: 2.0,
                centre_offset: -0.5,
                zone_centres: vec![0.5, 2.5],
            },
        }
    }

    #[test]
    fn a_whole_header_passes_and_each_fault_names_its_key() {
        assert_eq!(header().validate(), Ok(()));
        let mut h = header();
        h.version = TRUTH_VERSION + 1;
        assert!(
            h.validate()
                .unwrap_err()
                .to_string()
                .starts_with("version:")
        );
        let mut h = header();
        h.disturbance_pct.pop();
        let e = h.validate().unwrap_err().to_string();
        assert_eq!(e, "disturbance_pct: expected 4 values, got 3");
        let mut h = header();
        if let TrueResponse::DieResponse { zone_centres, .. } = &mut h.response {
            zone_centres[1] = f64::NAN;
        }
        let e = h.validate().unwrap_err().to_string();
        assert_eq!(e, "response.zone_centres: must be finite, got NaN");
        let mut h = header();
        h.response = TrueResponse::NoClosedForm;
        h.reference_pct = 101.0;
        let e = h.validate().unwrap_err().to_string();
        assert_eq!(e, "reference_pct: must be in 0..=100, got 101");
        let measured = || TruthHeader {
            response: TrueResponse::SteadyState {
                step_pct: 2.0,
                gain: vec![
                    vec![0.1, -0.05, -0.03, -0.02],
                    vec![-0.02, -0.03, -0.05, 0.1],
                ],
                zone_centres: vec![0.0, 3.0],
            },
            ..header()
        };
        assert_eq!(measured().validate(), Ok(()));
        let mut h = measured();
        if let TrueResponse::SteadyState { gain, .. } = &mut h.response {
            gain[1].pop();
        }
        let e = h.validate().unwrap_err().to_string();
        assert_eq!(e, "response.gain[]: expected 4 values, got 3");
        let mut h = measured();
        if let TrueResponse::SteadyState { gain, .. } = &mut h.response {
            gain[0][2] = f64::INFINITY;
        }
        let e = h.validate().unwrap_err().to_string();
        assert_eq!(e, "response.gain: must be finite, got inf");
        let mut h = measured();
        if let TrueResponse::SteadyState { step_pct, .. } = &mut h.response {
            *step_pct = 0.0;
        }
        let e = h.validate().unwrap_err().to_string();
        assert_eq!(e, "response.step_pct: must be positive, got 0");
    }

    #[test]
    fn header_and_record_round_trip_through_json() {
        let h = header();
        let text = serde_json::to_string(&h).unwrap();
        assert!(text.contains(r#""kind":"die-response""#), "{text}");
        assert_eq!(serde_json::from_str::<TruthHeader>(&text).unwrap(), h);
        let none = TruthHeader {
            response: TrueResponse::NoClosedForm,
            ..header()
        };
        let text = serde_json::to_string(&none).unwrap();
        assert!(
            text.contains(r#""response":{"kind":"no-closed-form"}"#),
            "{text}"
        );
        assert_eq!(serde_json::from_str::<TruthHeader>(&text).unwrap(), none);
        let applied = [50.0, 51.5];
        let r = TruthRecord {
            t_s: 12.5,
            lane_pct: vec![0.1, -0.1, 0.2, -0.2].into(),
            applied_pct: applied.as_slice().into(),
        };
        let back: TruthRecord = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back, r);
        // A field the format does not know is refused, not skipped.
        let extra = r#"{"t_s":1,"lane_pct":[],"applied_pct":[],"x":0}"#;
        assert!(serde_json::from_str::<TruthRecord>(extra).is_err());
    }
}
