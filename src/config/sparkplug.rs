//! `[sparkplug]` configuration: the raw TOML table ([`RawSparkplug`]) and the validated
//! [`SparkplugConfig`] the Sparkplug B publisher (src/sparkplug/) runs on. Keys in errors are
//! prefixed `sparkplug.`.

use std::path::PathBuf;
use std::time::Duration;

use serde::Deserialize;

use crate::config::{FieldError, check};

/// The `[sparkplug]` table as written; every key has a default.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawSparkplug {
    /// Off unless set: a plant names its own broker.
    pub enabled: bool,
    /// The MQTT broker (host name or address) and its TCP port.
    pub host: String,
    pub port: i64,
    /// Sparkplug group and edge node ids (`spBv1.0/<group>/…/<edge node>/<line id>`).
    pub group_id: String,
    pub edge_node_id: String,
    /// MQTT client id; empty = `filmcd-<edge node id>`.
    pub client_id: String,
    /// MQTT keepalive, s: the broker sends the NDEATH will about 1.5 times this after the
    /// runtime stops answering.
    pub keepalive_s: f64,
    /// Wait between connection attempts: doubling from min to max, s.
    pub reconnect_min_s: f64,
    pub reconnect_max_s: f64,
    /// `sparkplug-disconnected` is raised once the broker has been unreachable this long, s.
    pub disconnected_alarm_s: f64,
    /// Traverses waiting to be published; more are dropped and counted.
    pub queue_messages: i64,
    /// How often the node's own counters go out as NDATA (when changed), s.
    pub node_data_s: f64,
    /// Broker login: empty username = none. The password is the first line of the file.
    pub username: String,
    pub password_file: String,
}

impl Default for RawSparkplug {
    fn default() -> Self {
        Self {
            enabled: false,
            host: "127.0.0.1".into(),
            port: 1883,
            group_id: "filmcd".into(),
            edge_node_id: "filmcd".into(),
            client_id: String::new(),
            keepalive_s: 10.0,
            reconnect_min_s: 0.5,
            reconnect_max_s: 30.0,
            disconnected_alarm_s: 30.0,
            queue_messages: 16,
            node_data_s: 10.0,
            username: String::new(),
            password_file: String::new(),
        }
    }
}

/// Validated Sparkplug settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SparkplugConfig {
    pub host: String,
    pub port: u16,
    pub group_id: String,
    pub edge_node_id: String,
    pub client_id: String,
    pub keepalive: Duration,
    pub reconnect_min: Duration,
    pub reconnect_max: Duration,
    pub disconnected_alarm: Duration,
    pub queue_messages: usize,
    pub node_data_every: Duration,
    /// Username and the file its password is read from at start.
    pub login: Option<(String, PathBuf)>,
}

/// A Sparkplug id (group, edge node) is one MQTT topic level: no `/`, `+`, `#`, and kept to a
/// plain set of characters so every host application takes it.
fn sparkplug_id(key: &str, v: &str) -> Result<String, FieldError> {
    if v.is_empty()
        || v.len() > 64
        || !v
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
    {
        return Err(FieldError::new(
            key,
            format!("must be 1–64 characters of [A-Za-z0-9_.-], got {v:?}"),
        ));
    }
    Ok(v.to_string())
}

/// Validates the raw table; `None` when Sparkplug is off.
pub fn validate(raw: RawSparkplug) -> Result<Option<SparkplugConfig>, FieldError> {
    if !raw.enabled {
        return Ok(None);
    }
    let host = raw.host.trim();
    if host.is_empty() || host.contains(char::is_whitespace) {
        return Err(FieldError::new(
            "sparkplug.host",
            format!("must name the broker's host, got {:?}", raw.host),
        ));
    }
    let port = check::int_in_range("sparkplug.port", raw.port, 1, 65_535)? as u16;
    let group_id = sparkplug_id("sparkplug.group_id", &raw.group_id)?;
    let edge_node_id = sparkplug_id("sparkplug.edge_node_id", &raw.edge_node_id)?;
    let client_id = if raw.client_id.is_empty() {
        format!("filmcd-{edge_node_id}")
    } else {
        sparkplug_id("sparkplug.client_id", &raw.client_id)?
    };
    // MQTT's keepalive is whole seconds, at most 65535.
    let keepalive = check::in_range("sparkplug.keepalive_s", raw.keepalive_s, 1.0, 65_535.0)?;
    let min = check::in_range(
        "sparkplug.reconnect_min_s",
        raw.reconnect_min_s,
        0.01,
        3600.0,
    )?;
    let max = check::in_range(
        "sparkplug.reconnect_max_s",
        raw.reconnect_max_s,
        0.01,
        3600.0,
    )?;
    if max < min {
        return Err(FieldError::new(
            "sparkplug.reconnect_max_s",
            format!("must be at least sparkplug.reconnect_min_s ({min}), got {max}"),
        ));
    }
    let alarm = check::in_range(
        "sparkplug.disconnected_alarm_s",
        raw.disconnected_alarm_s,
        0.0,
        86_400.0,
    )?;
    let queue = check::int_in_range("sparkplug.queue_messages", raw.queue_messages, 1, 4096)?;
    let node_data = check::in_range("sparkplug.node_data_s", raw.node_data_s, 0.1, 3600.0)?;
    let login = match (raw.username.is_empty(), raw.password_file.is_empty()) {
        (true, true) => None,
        (false, false) => Some((raw.username, PathBuf::from(raw.password_file))),
        (true, false) => {
            return Err(FieldError::new(
                "sparkplug.password_file",
                "needs sparkplug.username",
            ));
        }
        (false, true) => {
            return Err(FieldError::new(
                "sparkplug.username",
                "needs sparkplug.password_file (the password is never written in line.toml)",
            ));
        }
    };
    Ok(Some(SparkplugConfig {
        host: host.to_string(),
        port,
        group_id,
        edge_node_id,
        client_id,
        keepalive: Duration::from_secs(keepalive.round() as u64),
        reconnect_min: Duration::from_secs_f64(min),
        reconnect_max: Duration::from_secs_f64(max),
        disconnected_alarm: Duration::from_secs_f64(alarm),
        queue_messages: queue as usize,
        node_data_every: Duration::from_secs_f64(node_data),
        login,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on() -> RawSparkplug {
        RawSparkplug {
            enabled: true,
            ..RawSparkplug::default()
        }
    }

    #[test]
    fn off_by_default_and_on_with_enabled() {
        assert_eq!(validate(RawSparkplug::default()).unwrap(), None);
        let c = validate(on()).unwrap().unwrap();
        assert_eq!(c.client_id, "filmcd-filmcd");
        assert_eq!((c.port, c.keepalive), (1883, Duration::from_secs(10)));
        assert_eq!(c.login, None);
    }

    #[test]
    fn bad_values_name_their_key() {
        let bad = |r: RawSparkplug| validate(r).unwrap_err().key;
        assert_eq!(
            bad(RawSparkplug {
                group_id: "plant/a".into(),
                ..on()
            }),
            "sparkplug.group_id"
        );
        assert_eq!(
            bad(RawSparkplug {
                edge_node_id: "+".into(),
                ..on()
            }),
            "sparkplug.edge_node_id"
        );
        assert_eq!(bad(RawSparkplug { port: 0, ..on() }), "sparkplug.port");
        assert_eq!(
            bad(RawSparkplug {
                keepalive_s: f64::NAN,
                ..on()
            }),
            "sparkplug.keepalive_s"
        );
        assert_eq!(
            bad(RawSparkplug {
                reconnect_min_s: 5.0,
                reconnect_max_s: 1.0,
                ..on()
            }),
            "sparkplug.reconnect_max_s"
        );
        assert_eq!(
            bad(RawSparkplug {
                username: "line7".into(),
                ..on()
            }),
            "sparkplug.username"
        );
        assert_eq!(
            bad(RawSparkplug {
                host: " ".into(),
                ..on()
            }),
            "sparkplug.host"
        );
    }
}
