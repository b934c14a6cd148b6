//! `[line_signals]` configuration: where the line's state comes from (docs/operations.md) and
//! when the loop closes again after a stop or a break.

use std::time::Duration;

use serde::Deserialize;

use crate::config::{FieldError, check};
use filmcd_core::line_state::EngageRule;
use filmcd_core::wire::line_plc::LinePlc;

/// The `[line_signals]` table as written; every key has a default.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawLineSignals {
    /// `"none"`: the runtime has no line signals and treats the line as running (the gauge's
    /// staleness stands in for a stop); `"can"`: the line PLC's status message on the die-bolt
    /// bus.
    pub source: String,
    /// The line PLC's CANopen node id (its status is TPDO1, COB-ID 0x180 + id).
    pub plc_node_id: i64,
    /// No fresh status message for this long: the state is `line-signal-lost`, ms.
    pub timeout_ms: f64,
    /// Consecutive valid traverses at a stable speed before the loop closes again.
    pub engage_traverses: i64,
    /// Largest speed change over those traverses, % of the first one's speed.
    pub stable_speed_pct: f64,
}

impl Default for RawLineSignals {
    fn default() -> Self {
        Self {
            source: "none".into(),
            plc_node_id: 112,
            timeout_ms: 1000.0,
            engage_traverses: 3,
            stable_speed_pct: 2.0,
        }
    }
}

/// Validated line-signal settings; `plc` is `None` with `source = "none"`.
#[derive(Debug, Clone, PartialEq)]
pub struct LineSignalsConfig {
    pub plc: Option<LinePlc>,
    pub timeout_cycles: u64,
    pub engage: EngageRule,
}

impl LineSignalsConfig {
    /// No line signals: the state machine is not run.
    pub fn none() -> Self {
        Self {
            plc: None,
            timeout_cycles: 1,
            engage: EngageRule::default(),
        }
    }
}

pub fn validate(raw: &RawLineSignals, period: Duration) -> Result<LineSignalsConfig, FieldError> {
    let node = check::int_in_range("line_signals.plc_node_id", raw.plc_node_id, 1, 127)?;
    let ms = check::in_range("line_signals.timeout_ms", raw.timeout_ms, 1.0, 60_000.0)?;
    let traverses = check::int_in_range(
        "line_signals.engage_traverses",
        raw.engage_traverses,
        1,
        100,
    )?;
    let tol = check::in_range(
        "line_signals.stable_speed_pct",
        raw.stable_speed_pct,
        0.0,
        50.0,
    )?;
    let engage = EngageRule {
        traverses: traverses as u32,
        speed_tolerance_pct: tol,
    };
    let timeout_cycles = ((ms / 1e3) / period.as_secs_f64()).ceil().max(1.0) as u64;
    let plc = match raw.source.as_str() {
        "none" => None,
        // 1..=127 checked above, so the node id is valid.
        "can" => LinePlc::new(node as u8).ok(),
        other => {
            return Err(FieldError::new(
                "line_signals.source",
                format!("must be \"none\" or \"can\", got {other:?}"),
            ));
        }
    };
    Ok(LineSignalsConfig {
        plc,
        timeout_cycles,
        engage,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_the_key_and_the_default_has_no_signals() {
        let p = Duration::from_millis(10);
        let d = validate(&RawLineSignals::default(), p).unwrap();
        assert_eq!(d.plc, None);
        assert_eq!(d.timeout_cycles, 100);
        let can = RawLineSignals {
            source: "can".into(),
            ..Default::default()
        };
        assert_eq!(
            validate(&can, p).unwrap().plc.map(|p| p.cob_id()),
            Some(0x1F0)
        );
        let bad = [
            RawLineSignals {
                source: "plc".into(),
                ..Default::default()
            },
            RawLineSignals {
                plc_node_id: 0,
                ..Default::default()
            },
            RawLineSignals {
                timeout_ms: f64::NAN,
                ..Default::default()
            },
            RawLineSignals {
                engage_traverses: 0,
                ..Default::default()
            },
            RawLineSignals {
                stable_speed_pct: -1.0,
                ..Default::default()
            },
        ];
        let keys = [
            "source",
            "plc_node_id",
            "timeout_ms",
            "engage_traverses",
            "stable_speed_pct",
        ];
        for (raw, key) in bad.iter().zip(keys) {
            let e = validate(raw, p).unwrap_err();
            assert_eq!(e.key, format!("line_signals.{key}"), "{e:?}");
        }
    }
}
