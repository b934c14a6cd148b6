//! Configuration of the die-bolt writer: the raw TOML/serde form and its validated form.

use filmcd_core::wire::diebolt::ZoneMap;
use serde::Deserialize;
use thiserror::Error;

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
        let v = self.safe_start_pct;
        if !(0.0..=100.0).contains(&v) {
            return Err(err(
                "safe_start_pct",
                format!("must be a number in 0..=100, got {v}"),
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
        })
    }
}
