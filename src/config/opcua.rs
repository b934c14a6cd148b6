//! `[opcua]` configuration: the raw TOML table ([`RawOpcua`]) and the validated [`OpcuaConfig`]
//! the OPC UA server (src/opcua/) runs on. Keys in errors are prefixed `opcua.`.

use std::path::PathBuf;

use serde::Deserialize;

use crate::config::{FieldError, check};
use crate::identity::ConnectionLimits;

/// The `[opcua]` table as written; every key has a default.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawOpcua {
    /// Off unless set: the server needs a users file and a client whose certificate is trusted.
    pub enabled: bool,
    /// Address the server listens on, also the host in the endpoint URL it advertises.
    pub host: String,
    pub port: i64,
    /// Security policy of the one endpoint, always signed and encrypted (there is no unsecured
    /// endpoint): `Basic256Sha256`, `Aes128Sha256RsaOaep` or `Aes256Sha256RsaPss`.
    pub security_policy: String,
    /// Users, roles and argon2id password hashes: the HMI's file (`filmcd hmi-user`).
    pub users_file: String,
    /// Sessions without a user may read (never write); off: every session needs a user.
    pub anonymous_read: bool,
    /// The server's certificate and key (made at first start) and the trusted and rejected
    /// client certificates.
    pub pki_dir: String,
    /// Sessions at once, whoever holds them (activated or not), and the sessions lower roles
    /// may not take: viewers and anonymous sessions leave the operators' and engineers' slots
    /// free, operators the engineers'.
    pub max_sessions: i64,
    pub reserved_operator_sessions: i64,
    pub reserved_engineer_sessions: i64,
    /// The longest a session may go without a request before the server drops it (a client
    /// asking for longer gets this), s: how soon an abandoned session frees its slot.
    pub session_timeout_s: f64,
}

impl Default for RawOpcua {
    fn default() -> Self {
        Self {
            enabled: false,
            host: "127.0.0.1".into(),
            port: 4840,
            security_policy: "Basic256Sha256".into(),
            users_file: "/etc/filmcd/hmi-users.toml".into(),
            anonymous_read: false,
            pki_dir: "/var/lib/filmcd/opcua-pki".into(),
            max_sessions: 16,
            reserved_operator_sessions: 2,
            reserved_engineer_sessions: 1,
            session_timeout_s: 60.0,
        }
    }
}

/// Security policy of the endpoint (message security is always sign and encrypt).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SecurityPolicy {
    Basic256Sha256,
    Aes128Sha256RsaOaep,
    Aes256Sha256RsaPss,
}

/// Validated OPC UA settings.
#[derive(Debug, Clone, PartialEq)]
pub struct OpcuaConfig {
    pub host: String,
    pub port: u16,
    pub security_policy: SecurityPolicy,
    pub users_file: PathBuf,
    pub anonymous_read: bool,
    pub pki_dir: PathBuf,
    /// `max` is `opcua.max_sessions`.
    pub sessions: ConnectionLimits,
    pub session_timeout_ms: u64,
}

fn absolute(key: &str, v: &str) -> Result<PathBuf, FieldError> {
    if !v.starts_with('/') {
        return Err(FieldError::new(
            key,
            format!("must be an absolute path, got {v:?}"),
        ));
    }
    Ok(PathBuf::from(v))
}

/// Validates the raw table; `None` when the server is off.
pub fn validate(raw: RawOpcua) -> Result<Option<OpcuaConfig>, FieldError> {
    if !raw.enabled {
        return Ok(None);
    }
    let host = raw.host.trim();
    if host.is_empty() || host.contains(|c: char| c.is_whitespace() || c == '/') {
        return Err(FieldError::new(
            "opcua.host",
            format!("must be a host name or address, got {:?}", raw.host),
        ));
    }
    let port = check::int_in_range("opcua.port", raw.port, 1, 65_535)? as u16;
    let security_policy = match raw.security_policy.as_str() {
        "Basic256Sha256" => SecurityPolicy::Basic256Sha256,
        "Aes128Sha256RsaOaep" => SecurityPolicy::Aes128Sha256RsaOaep,
        "Aes256Sha256RsaPss" => SecurityPolicy::Aes256Sha256RsaPss,
        other => {
            return Err(FieldError::new(
                "opcua.security_policy",
                format!(
                    "must be \"Basic256Sha256\", \"Aes128Sha256RsaOaep\" or \
                     \"Aes256Sha256RsaPss\", got {other:?}"
                ),
            ));
        }
    };
    let users_file = absolute("opcua.users_file", &raw.users_file)?;
    let pki_dir = absolute("opcua.pki_dir", &raw.pki_dir)?;
    let max = check::int_in_range("opcua.max_sessions", raw.max_sessions, 1, 1024)? as usize;
    let reserved = |key: &str, v: i64| check::int_in_range(key, v, 0, 1024).map(|v| v as usize);
    let op = reserved(
        "opcua.reserved_operator_sessions",
        raw.reserved_operator_sessions,
    )?;
    let eng = reserved(
        "opcua.reserved_engineer_sessions",
        raw.reserved_engineer_sessions,
    )?;
    let sessions = ConnectionLimits::new(max, op, eng)
        .map_err(|e| FieldError::new("opcua.reserved_operator_sessions", e.to_string()))?;
    let timeout = check::in_range(
        "opcua.session_timeout_s",
        raw.session_timeout_s,
        5.0,
        3600.0,
    )?;
    Ok(Some(OpcuaConfig {
        host: host.to_string(),
        port,
        security_policy,
        users_file,
        anonymous_read: raw.anonymous_read,
        pki_dir,
        sessions,
        session_timeout_ms: (timeout * 1000.0).round() as u64,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on() -> RawOpcua {
        RawOpcua {
            enabled: true,
            ..RawOpcua::default()
        }
    }

    #[test]
    fn off_by_default_and_secured_without_anonymous_when_on() {
        assert_eq!(validate(RawOpcua::default()).unwrap(), None);
        let c = validate(on()).unwrap().unwrap();
        assert_eq!(c.security_policy, SecurityPolicy::Basic256Sha256);
        assert!(!c.anonymous_read);
        assert_eq!(c.port, 4840);
    }

    #[test]
    fn bad_values_name_their_key() {
        let bad = |r: RawOpcua| validate(r).unwrap_err().key;
        assert_eq!(bad(RawOpcua { port: 0, ..on() }), "opcua.port");
        assert_eq!(
            bad(RawOpcua {
                security_policy: "None".into(),
                ..on()
            }),
            "opcua.security_policy"
        );
        assert_eq!(
            bad(RawOpcua {
                users_file: "users.toml".into(),
                ..on()
            }),
            "opcua.users_file"
        );
        assert_eq!(
            bad(RawOpcua {
                pki_dir: "pki".into(),
                ..on()
            }),
            "opcua.pki_dir"
        );
        assert_eq!(
            bad(RawOpcua {
                host: "a b".into(),
                ..on()
            }),
            "opcua.host"
        );
        assert_eq!(
            bad(RawOpcua {
                max_sessions: 0,
                ..on()
            }),
            "opcua.max_sessions"
        );
        assert_eq!(
            bad(RawOpcua {
                max_sessions: 2,
                ..on()
            }),
            "opcua.reserved_operator_sessions",
            "2 + 1 reserved slots exceed 2 sessions"
        );
        assert_eq!(
            bad(RawOpcua {
                session_timeout_s: f64::NAN,
                ..on()
            }),
            "opcua.session_timeout_s"
        );
    }

    #[test]
    fn viewers_leave_the_reserved_sessions_free() {
        let c = validate(on()).unwrap().unwrap();
        assert_eq!(c.sessions.share(crate::identity::Role::Viewer), 13);
        assert_eq!(c.sessions.share(crate::identity::Role::Operator), 15);
        assert_eq!(c.sessions.share(crate::identity::Role::Engineer), 16);
        assert_eq!(c.session_timeout_ms, 60_000);
    }
}
