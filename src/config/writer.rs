//! Configuration of the die-bolt writer: the raw TOML/serde form and its validated form.

use filmcd_core::wire::diebolt::ZoneMap;
use serde::Deserialize;
use thiserror::Error;

use super::FieldError;

/// A setpoint range, % of heater power, within 0–100: the writer's hard limits (it never sends
/// outside them) and the narrower range an operator may give a manual setpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointLimits {
    pub min_pct: f64,
    pub max_pct: f64,
}

impl SetpointLimits {
    pub const FULL: SetpointLimits = SetpointLimits {
        min_pct: 0.0,
        max_pct: 100.0,
    };

    /// `key` names the configuration entry the limits come from, for the error.
    pub fn new(key: &str, min_pct: f64, max_pct: f64) -> Result<Self, FieldError> {
        let ok = min_pct.is_finite()
            && max_pct.is_finite()
            && 0.0 <= min_pct
            && min_pct < max_pct
            && max_pct <= 100.0;
        if ok {
            Ok(Self { min_pct, max_pct })
        } else {
            Err(FieldError::new(
                key,
                format!("must satisfy 0 <= min < max <= 100, got {min_pct}..{max_pct}"),
            ))
        }
    }

    /// False for NaN and infinities.
    pub fn contains(&self, v: f64) -> bool {
        (self.min_pct..=self.max_pct).contains(&v)
    }

    pub fn contains_range(&self, inner: &SetpointLimits) -> bool {
        self.min_pct <= inner.min_pct && inner.max_pct <= self.max_pct
    }
}

/// The writer's config as written in the runtime config file (e.g. under `[can.writer]`).
/// All periods count controller cycles: the writer never reads a clock.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoltWriterConfigRaw {
    pub zones: usize,
    pub zones_per_node: usize,
    pub first_node_id: u8,
    pub max_move_pct_per_write: f64,
    pub write_every_cycles: u32,
    pub heartbeat_timeout_cycles: u32,
    pub startup_timeout_cycles: u32,
    pub reconnect_backoff_min_cycles: u32,
    pub reconnect_backoff_max_cycles: u32,
    /// Setpoint for zones whose heater reported nothing before the first write.
    pub safe_start_pct: f64,
    /// The writer never sends a setpoint outside these, %.
    pub setpoint_min_pct: f64,
    pub setpoint_max_pct: f64,
}

/// A config error naming the key path and the reason.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{key}: {reason}")]
pub struct BoltWriterConfigError {
    pub key: String,
    pub reason: String,
}

/// Validated writer config (see [`BoltWriterConfigRaw`] for the meaning of each field).
#[derive(Debug, Clone, PartialEq)]
pub struct BoltWriterConfig {
    pub zone_map: ZoneMap,
    pub max_move_pct_per_write: f64,
    pub write_every_cycles: u32,
    pub heartbeat_timeout_cycles: u32,
    pub startup_timeout_cycles: u32,
    pub reconnect_backoff_min_cycles: u32,
    pub reconnect_backoff_max_cycles: u32,
    pub safe_start_pct: f64,
    pub limits: SetpointLimits,
}

impl BoltWriterConfigRaw {
    /// Validates, naming keys as `{prefix}.{field}` in errors (prefix e.g. `can.writer`).
    pub fn validate(&self, prefix: &str) -> Result<BoltWriterConfig, BoltWriterConfigError> {
        let err = |field: &str, reason: String| BoltWriterConfigError {
            key: if prefix.is_empty() {
                field.to_owned()
            } else {
                format!("{prefix}.{field}")
            },
            reason,
        };
        let zone_map = ZoneMap::new(self.zones, self.zones_per_node, self.first_node_id)
            .map_err(|e| err(e.key(), e.reason()))?;
        let v = self.max_move_pct_per_write;
        if !(v.is_finite() && v > 0.0 && v <= 100.0) {
            return Err(err(
                "max_move_pct_per_write",
                format!("must be a number in (0, 100], got {v}"),
            ));
        }
        let limits = SetpointLimits::new("", self.setpoint_min_pct, self.setpoint_max_pct)
            .map_err(|e| err("setpoint_min_pct", e.reason))?;
        let v = self.safe_start_pct;
        if !limits.contains(v) {
            return Err(err(
                "safe_start_pct",
                format!(
                    "must be a number within the setpoint limits {}..={}, got {v}",
                    limits.min_pct, limits.max_pct
                ),
            ));
        }
        for (field, v) in [
            ("write_every_cycles", self.write_every_cycles),
            ("heartbeat_timeout_cycles", self.heartbeat_timeout_cycles),
            (
                "reconnect_backoff_min_cycles",
                self.reconnect_backoff_min_cycles,
            ),
        ] {
            if v == 0 {
                return Err(err(field, "must be at least 1, got 0".to_owned()));
            }
        }
        if self.reconnect_backoff_max_cycles < self.reconnect_backoff_min_cycles {
            return Err(err(
                "reconnect_backoff_max_cycles",
                format!(
                    "must be at least reconnect_backoff_min_cycles ({}), got {}",
                    self.reconnect_backoff_min_cycles, self.reconnect_backoff_max_cycles
                ),
            ));
        }
        Ok(BoltWriterConfig {
            zone_map,
            max_move_pct_per_write: self.max_move_pct_per_write,
            write_every_cycles: self.write_every_cycles,
            heartbeat_timeout_cycles: self.heartbeat_timeout_cycles,
            startup_timeout_cycles: self.startup_timeout_cycles,
            reconnect_backoff_min_cycles: self.reconnect_backoff_min_cycles,
            reconnect_backoff_max_cycles: self.reconnect_backoff_max_cycles,
            safe_start_pct: self.safe_start_pct,
            limits,
        })
    }
}
