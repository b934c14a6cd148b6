//! `[hmi]` configuration: the raw TOML table ([`RawHmi`]) and the validated [`HmiConfig`] the
//! web HMI runs on. Keys in errors are prefixed `hmi.`.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use serde::Deserialize;

use crate::config::{FieldError, check};
use crate::identity::ConnectionLimits;

/// The `[hmi]` table as written; every key has a default.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawHmi {
    /// Off unless set: the HMI needs a users file, which a fresh host does not have.
    pub enabled: bool,
    /// Address and port the HTTP server listens on.
    pub listen: String,
    /// The users file (names, roles, argon2id password hashes); `filmcd hmi-user` writes it.
    pub users_file: String,
    /// PEM certificate chain and private key; both empty = plain HTTP, both set = HTTPS only.
    pub tls_cert: String,
    pub tls_key: String,
    /// Live streams (one per open browser page) at once, and the streams lower roles may not
    /// take.
    pub max_streams: i64,
    pub reserved_operator_streams: i64,
    pub reserved_engineer_streams: i64,
    /// TCP connections at once, whoever holds them (requests are short; streams counted above).
    pub max_connections: i64,
    /// A client that has not sent its request headers within this time is disconnected, s.
    pub header_timeout_s: f64,
    /// A session unused for this long ends; the user logs in again, s.
    pub session_idle_s: f64,
    /// Traverses kept in memory for the contour and the trends.
    pub contour_traverses: i64,
    pub trend_traverses: i64,
}

impl Default for RawHmi {
    fn default() -> Self {
        Self {
            enabled: false,
            listen: "127.0.0.1:8080".into(),
            users_file: "/etc/filmcd/hmi-users.toml".into(),
            tls_cert: String::new(),
            tls_key: String::new(),
            max_streams: 64,
            reserved_operator_streams: 4,
            reserved_engineer_streams: 2,
            max_connections: 256,
            header_timeout_s: 10.0,
            session_idle_s: 8.0 * 3600.0,
            contour_traverses: 120,
            trend_traverses: 3600,
        }
    }
}

/// Where the certificate and key come from when the HMI serves HTTPS.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    pub cert: PathBuf,
    pub key: PathBuf,
}

/// Validated HMI settings.
#[derive(Debug, Clone, PartialEq)]
pub struct HmiConfig {
    pub listen: SocketAddr,
    pub users_file: PathBuf,
    pub tls: Option<TlsFiles>,
    pub streams: ConnectionLimits,
    pub max_connections: usize,
    pub header_timeout: Duration,
    pub session_idle: Duration,
    pub contour_traverses: usize,
    pub trend_traverses: usize,
}

/// Validates the raw table; `None` when the HMI is not enabled.
pub fn validate(raw: RawHmi) -> Result<Option<HmiConfig>, FieldError> {
    if !raw.enabled {
        return Ok(None);
    }
    let listen: SocketAddr = raw.listen.parse().map_err(|_| {
        FieldError::new(
            "hmi.listen",
            format!(
                "must be an address and port like \"127.0.0.1:8080\", got {:?}",
                raw.listen
            ),
        )
    })?;
    if !raw.users_file.starts_with('/') {
        return Err(FieldError::new(
            "hmi.users_file",
            format!("must be an absolute path, got {:?}", raw.users_file),
        ));
    }
    let tls = match (raw.tls_cert.is_empty(), raw.tls_key.is_empty()) {
        (true, true) => None,
        (false, false) => Some(TlsFiles {
            cert: PathBuf::from(&raw.tls_cert),
            key: PathBuf::from(&raw.tls_key),
        }),
        (true, false) => {
            return Err(FieldError::new(
                "hmi.tls_cert",
                "is empty while hmi.tls_key is set; give both or neither",
            ));
        }
        (false, true) => {
            return Err(FieldError::new(
                "hmi.tls_key",
                "is empty while hmi.tls_cert is set; give both or neither",
            ));
        }
    };
    let max_streams = check::int_in_range("hmi.max_streams", raw.max_streams, 1, 4096)? as usize;
    let op = check::int_in_range(
        "hmi.reserved_operator_streams",
        raw.reserved_operator_streams,
        0,
        4096,
    )? as usize;
    let eng = check::int_in_range(
        "hmi.reserved_engineer_streams",
        raw.reserved_engineer_streams,
        0,
        4096,
    )? as usize;
    let streams = ConnectionLimits::new(max_streams, op, eng)
        .map_err(|e| FieldError::new("hmi.reserved_operator_streams", e.to_string()))?;
    let max_connections =
        check::int_in_range("hmi.max_connections", raw.max_connections, 1, 65_536)? as usize;
    if max_connections < max_streams {
        return Err(FieldError::new(
            "hmi.max_connections",
            format!(
                "must be at least hmi.max_streams ({max_streams}): every stream is a connection, \
                 got {max_connections}"
            ),
        ));
    }
    let header_timeout = Duration::from_secs_f64(check::in_range(
        "hmi.header_timeout_s",
        raw.header_timeout_s,
        0.1,
        600.0,
    )?);
    let session_idle = Duration::from_secs_f64(check::in_range(
        "hmi.session_idle_s",
        raw.session_idle_s,
        10.0,
        7.0 * 86_400.0,
    )?);
    let contour_traverses =
        check::int_in_range("hmi.contour_traverses", raw.contour_traverses, 1, 2000)? as usize;
    let trend_traverses =
        check::int_in_range("hmi.trend_traverses", raw.trend_traverses, 1, 100_000)? as usize;
    Ok(Some(HmiConfig {
        listen,
        users_file: PathBuf::from(raw.users_file),
        tls,
        streams,
        max_connections,
        header_timeout,
        session_idle,
        contour_traverses,
        trend_traverses,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on() -> RawHmi {
        RawHmi {
            enabled: true,
            ..RawHmi::default()
        }
    }

    #[test]
    fn the_hmi_is_off_unless_enabled() {
        assert_eq!(validate(RawHmi::default()).unwrap(), None);
    }

    #[test]
    fn defaults_listen_on_loopback_only() {
        let c = validate(on()).unwrap().unwrap();
        assert!(c.listen.ip().is_loopback());
        assert!(c.tls.is_none());
    }

    #[test]
    fn a_key_without_a_certificate_is_refused_by_name() {
        let raw = RawHmi {
            tls_key: "/etc/filmcd/key.pem".into(),
            ..on()
        };
        let e = validate(raw).unwrap_err();
        assert_eq!(e.key, "hmi.tls_cert");
    }

    #[test]
    fn a_bad_listen_address_names_the_key() {
        let raw = RawHmi {
            listen: "localhost".into(),
            ..on()
        };
        assert_eq!(validate(raw).unwrap_err().key, "hmi.listen");
    }

    #[test]
    fn reserved_streams_beyond_the_limit_are_refused() {
        let raw = RawHmi {
            max_streams: 4,
            reserved_operator_streams: 4,
            reserved_engineer_streams: 1,
            ..on()
        };
        assert_eq!(
            validate(raw).unwrap_err().key,
            "hmi.reserved_operator_streams"
        );
    }
}
