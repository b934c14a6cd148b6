//! `[socket]` configuration: the raw TOML table ([`RawSocket`]) and the validated
//! [`SocketConfig`] the control socket runs on. Keys in errors are prefixed `socket.` so the
//! runtime can embed the table as `[socket]` in its own file.

use std::path::PathBuf;
use std::time::Duration;

use serde::Deserialize;

use crate::config::writer::SetpointLimits;
use crate::config::{FieldError, check};
use crate::identity::{ConnectionLimits, Members, RoleMap};

/// The `[socket]` table as written; every key has a default.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawSocket {
    /// Path of the Unix socket; its directory must exist (systemd's RuntimeDirectory).
    pub path: String,
    /// Group owning the socket file: a group name or a numeric gid; empty keeps the process's.
    pub group: String,
    /// File mode of the socket, as an octal string ("0660").
    pub mode: String,
    pub viewer_uids: Vec<i64>,
    pub viewer_gids: Vec<i64>,
    pub operator_uids: Vec<i64>,
    pub operator_gids: Vec<i64>,
    pub engineer_uids: Vec<i64>,
    pub engineer_gids: Vec<i64>,
    pub max_connections: i64,
    /// Connections viewers may not take (kept for operators and engineers).
    pub reserved_operator_connections: i64,
    /// Connections only engineers may take.
    pub reserved_engineer_connections: i64,
    pub idle_timeout_s: f64,
    /// How long one answer or event may take to write before the client is dropped.
    pub write_timeout_s: f64,
    pub max_request_bytes: i64,
    /// How long a change waits for the bolt-writer to report it applied.
    pub command_timeout_s: f64,
    /// How often the socket thread reads the shared-memory payloads.
    pub poll_interval_ms: f64,
    /// Where the operator state is kept across restarts; empty disables persistence.
    pub persist_path: String,
    /// The range an operator may give a manual setpoint, % (within the writer's limits).
    pub manual_min_pct: f64,
    pub manual_max_pct: f64,
}

impl Default for RawSocket {
    fn default() -> Self {
        Self {
            path: "/run/filmcd/control.sock".into(),
            group: String::new(),
            mode: "0660".into(),
            viewer_uids: Vec::new(),
            viewer_gids: Vec::new(),
            operator_uids: Vec::new(),
            operator_gids: Vec::new(),
            engineer_uids: Vec::new(),
            engineer_gids: Vec::new(),
            max_connections: 16,
            reserved_operator_connections: 2,
            reserved_engineer_connections: 1,
            idle_timeout_s: 300.0,
            write_timeout_s: 5.0,
            max_request_bytes: 64 * 1024,
            command_timeout_s: 2.0,
            poll_interval_ms: 10.0,
            persist_path: "/var/lib/filmcd/state.json".into(),
            manual_min_pct: 0.0,
            manual_max_pct: 100.0,
        }
    }
}

/// Validated socket settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SocketConfig {
    pub path: PathBuf,
    /// Gid to chown the socket file to; `None` keeps the process's group.
    pub group: Option<u32>,
    pub mode: u32,
    /// Who is a viewer, an operator, an engineer.
    pub roles: RoleMap,
    /// The connection limit and its slots reserved for operators and engineers.
    pub connections: ConnectionLimits,
    pub idle_timeout: Duration,
    /// A write not done within this closes the connection (a client that stopped reading).
    pub write_timeout: Duration,
    pub max_request_bytes: usize,
    pub command_timeout: Duration,
    pub poll_interval: Duration,
    pub persist_path: Option<PathBuf>,
    pub manual_limits: SetpointLimits,
    /// The line's recipes (`[recipes]`), for `recipes`, `recipe` and `load-recipe`: the index
    /// of one travels in the load command.
    pub recipes: Vec<super::recipe::Recipe>,
    /// `fdd.settle_traverses`, for the alarm log's suppression of the fault alarms.
    pub fdd_settle_traverses: u64,
}

/// Validates the raw table. Group names are resolved here (getgrnam), so a typo fails at start.
pub fn validate(raw: RawSocket) -> Result<SocketConfig, FieldError> {
    if !raw.path.starts_with('/') || raw.path.len() > 107 {
        return Err(FieldError::new(
            "socket.path",
            format!(
                "must be an absolute path of at most 107 bytes (sun_path), got {:?}",
                raw.path
            ),
        ));
    }
    let group = if raw.group.is_empty() {
        None
    } else {
        Some(resolve_group(&raw.group)?)
    };
    let mode = u32::from_str_radix(raw.mode.trim_start_matches("0o"), 8)
        .ok()
        .filter(|m| *m <= 0o777)
        .ok_or_else(|| {
            FieldError::new(
                "socket.mode",
                format!(
                    "must be an octal file mode like \"0660\", got {:?}",
                    raw.mode
                ),
            )
        })?;
    if mode & 0o002 != 0 {
        // A world-writable socket would let any local user reach the peer-credential check
        // only; refuse it so the file mode stays the first line of defence.
        return Err(FieldError::new(
            "socket.mode",
            format!("must not be world-writable, got {:?}", raw.mode),
        ));
    }
    let idle = check::in_range("socket.idle_timeout_s", raw.idle_timeout_s, 0.01, 86_400.0)?;
    let write = check::in_range("socket.write_timeout_s", raw.write_timeout_s, 0.01, 600.0)?;
    let cmd = check::in_range(
        "socket.command_timeout_s",
        raw.command_timeout_s,
        0.01,
        60.0,
    )?;
    let poll = check::in_range("socket.poll_interval_ms", raw.poll_interval_ms, 1.0, 1000.0)?;
    let connections = connection_limits(&raw)?;
    Ok(SocketConfig {
        path: PathBuf::from(raw.path),
        group,
        mode,
        roles: RoleMap::new(
            members("viewer", &raw.viewer_uids, &raw.viewer_gids)?,
            members("operator", &raw.operator_uids, &raw.operator_gids)?,
            members("engineer", &raw.engineer_uids, &raw.engineer_gids)?,
        ),
        connections,
        idle_timeout: Duration::from_secs_f64(idle),
        write_timeout: Duration::from_secs_f64(write),
        max_request_bytes: check::int_in_range(
            "socket.max_request_bytes",
            raw.max_request_bytes,
            256,
            1 << 20,
        )? as usize,
        command_timeout: Duration::from_secs_f64(cmd),
        poll_interval: Duration::from_secs_f64(poll / 1000.0),
        persist_path: if raw.persist_path.is_empty() {
            None
        } else if raw.persist_path.starts_with('/') {
            Some(PathBuf::from(raw.persist_path))
        } else {
            return Err(FieldError::new(
                "socket.persist_path",
                format!(
                    "must be an absolute path or empty, got {:?}",
                    raw.persist_path
                ),
            ));
        },
        manual_limits: SetpointLimits::new(
            "socket.manual_min_pct",
            raw.manual_min_pct,
            raw.manual_max_pct,
        )?,
        // Set once the recipe folder and `[fdd]` are read (`RuntimeConfig::from_toml`).
        recipes: Vec::new(),
        fdd_settle_traverses: 0,
    })
}

fn members(role: &str, uids: &[i64], gids: &[i64]) -> Result<Members, FieldError> {
    Ok(Members {
        uids: ids(&format!("socket.{role}_uids"), uids)?,
        gids: ids(&format!("socket.{role}_gids"), gids)?,
    })
}

fn connection_limits(raw: &RawSocket) -> Result<ConnectionLimits, FieldError> {
    let count = |key: &str, v: i64, min: i64| {
        check::int_in_range(&format!("socket.{key}"), v, min, 1024).map(|x| x as usize)
    };
    let max = count("max_connections", raw.max_connections, 1)?;
    let op = count(
        "reserved_operator_connections",
        raw.reserved_operator_connections,
        0,
    )?;
    let eng = count(
        "reserved_engineer_connections",
        raw.reserved_engineer_connections,
        0,
    )?;
    ConnectionLimits::new(max, op, eng).map_err(|e| {
        FieldError::new(
            "socket.reserved_operator_connections",
            format!("with socket.reserved_engineer_connections and socket.max_connections: {e}"),
        )
    })
}

fn ids(key: &str, v: &[i64]) -> Result<Vec<u32>, FieldError> {
    v.iter()
        .enumerate()
        .map(|(i, &id)| {
            check::int_in_range(&format!("{key}[{i}]"), id, 0, u32::MAX as i64 - 1)
                .map(|x| x as u32)
        })
        .collect()
}

fn resolve_group(name: &str) -> Result<u32, FieldError> {
    if let Ok(gid) = name.parse::<u32>() {
        return Ok(gid);
    }
    let err = || {
        FieldError::new(
            "socket.group",
            format!("must name an existing group or a numeric gid, got {name:?}"),
        )
    };
    let cname = std::ffi::CString::new(name).map_err(|_| err())?;
    let mut grp: libc::group = unsafe { core::mem::zeroed() };
    let mut buf = vec![0 as libc::c_char; 16 * 1024];
    let mut out: *mut libc::group = core::ptr::null_mut();
    // SAFETY: every pointer refers to a live local of the size given; getgrnam_r is reentrant.
    let rc = unsafe {
        libc::getgrnam_r(
            cname.as_ptr(),
            &mut grp,
            buf.as_mut_ptr(),
            buf.len(),
            &mut out,
        )
    };
    if rc != 0 || out.is_null() {
        return Err(err());
    }
    Ok(grp.gr_gid)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate() {
        let c = validate(RawSocket::default()).unwrap();
        assert_eq!(c.mode, 0o660);
        assert_eq!(c.max_request_bytes, 65536);
    }

    #[test]
    fn world_writable_mode_refused() {
        let raw = RawSocket {
            mode: "0666".into(),
            ..Default::default()
        };
        assert_eq!(validate(raw).unwrap_err().key, "socket.mode");
    }

    #[test]
    fn reservations_beyond_the_limit_refused() {
        let raw = RawSocket {
            max_connections: 2,
            ..Default::default()
        };
        let e = validate(raw).unwrap_err();
        assert_eq!(e.key, "socket.reserved_operator_connections");
        assert!(e.reason.contains("exceed the limit of 2"), "{}", e.reason);
        let raw = RawSocket {
            reserved_engineer_connections: -1,
            ..Default::default()
        };
        assert_eq!(
            validate(raw).unwrap_err().key,
            "socket.reserved_engineer_connections"
        );
    }
}
