//! Runtime configuration in two stages: [`raw`] is the TOML as written (unknown keys rejected),
//! [`RuntimeConfig`] is what the runtime runs on, every value range-checked.

mod error;
mod model_file;
pub use model_file::load_state_space;
pub mod raw;
pub mod socket;
pub mod writer;

pub use error::{ConfigError, FieldError, check};

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::ids::TaskId;
use crate::shm::{MAX_LANES, MAX_ZONES};
use filmcd_core::control::ControllerKind;

/// Where a task runs: inside the runtime's cycle thread, or in a process of its own
/// (`filmcd task <name>`), in which case the runtime skips it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    Local,
    External,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TaskConfig {
    pub divisor: u64,
    pub budget: Duration,
    pub placement: Placement,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SchedulerConfig {
    pub period: Duration,
    pub overrun_limit: u32,
    pub stats_publish_every: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RtConfig {
    pub mlockall: bool,
    /// SCHED_FIFO priority 1..=99; `None` keeps the normal scheduler.
    pub priority: Option<i32>,
    pub cpu_affinity: Vec<usize>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct GaugeConfig {
    pub listen: SocketAddr,
    pub stale_timeout: Duration,
    /// More malformed frames than this within `malformed_alarm_window` raise
    /// `gauge-malformed-frames`.
    pub malformed_alarm_count: u64,
    pub malformed_alarm_window: Duration,
}

#[derive(Debug, Clone, PartialEq)]
pub enum CanTransport {
    Cannelloni(SocketAddr),
    SocketCan(String),
}

#[derive(Debug, Clone, PartialEq)]
pub struct CanConfig {
    pub transport: CanTransport,
    pub zones_per_node: u8,
    pub first_node_id: u8,
}

#[derive(Debug, Clone)]
pub struct WriterConfig {
    pub bolt: writer::BoltWriterConfig,
    pub control_timeout_cycles: u64,
    pub connect_timeout: Duration,
}

#[derive(Debug, Clone)]
pub struct ControlConfig {
    pub controller: ControllerKind,
    pub edge_zones: usize,
    /// 0-based.
    pub disabled_zones: Vec<usize>,
    pub due_cycles: u64,
    pub model: filmcd_core::control::ControlModel,
    pub industrial: filmcd_core::control::IndustrialTuning,
    pub imc: filmcd_core::control::ImcTuning,
}

impl ControlConfig {
    /// The configured facts of every zone (edge, disabled) the writer derives zone states with.
    pub fn layout(&self, zones: usize) -> filmcd_core::zone::ZoneLayout {
        filmcd_core::zone::ZoneLayout::new(zones, self.edge_zones, &self.disabled_zones)
    }
}

/// The validated configuration of one runtime (one line).
#[derive(Debug, Clone)]
pub struct RuntimeConfig {
    pub file: PathBuf,
    pub line_id: String,
    pub zones: usize,
    pub lanes: usize,
    pub scheduler: SchedulerConfig,
    pub rt: RtConfig,
    pub tasks: [TaskConfig; 4],
    pub gauge: GaugeConfig,
    pub can: CanConfig,
    pub writer: WriterConfig,
    pub lanemap: filmcd_core::lanemap::LaneMapConfig,
    pub control: ControlConfig,
    pub socket: Option<socket::SocketConfig>,
}

impl RuntimeConfig {
    pub fn task(&self, id: TaskId) -> &TaskConfig {
        &self.tasks[id.index()]
    }

    /// Reads and validates a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.to_path_buf(),
            key: String::new(),
            reason: format!("cannot read: {e}"),
        })?;
        Self::from_toml(path, &text)
    }

    /// Parses and validates TOML text; `path` is used in error messages.
    pub fn from_toml(path: &Path, text: &str) -> Result<Self, ConfigError> {
        let mut raw: raw::RawRuntime = parse_toml(path, text)?;
        // One definition per key: the lane and zone counts are set in [line] only.
        if let Ok(table) = text.parse::<toml::Table>()
            && let Some(lm) = table.get("lanemap").and_then(|v| v.as_table())
        {
            for key in ["lanes", "zones"] {
                if lm.contains_key(key) {
                    return Err(FieldError::new(
                        format!("lanemap.{key}"),
                        format!("is set by line.{key}; remove it here"),
                    )
                    .in_file(path));
                }
            }
        }
        let source = model_file::apply(path, text, &mut raw)?;
        validate(path, raw).map_err(|e| model_file::attribute(e, path, source.as_ref()))
    }
}

/// Deserialises TOML into a raw struct, reporting the dotted key path of the offending value.
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    path: &Path,
    text: &str,
) -> Result<T, ConfigError> {
    let de = toml::Deserializer::parse(text).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        key: String::new(),
        reason: format!("not valid TOML: {}", e.message()),
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        let key = if key == "." { String::new() } else { key };
        ConfigError {
            file: path.to_path_buf(),
            key,
            reason: e.into_inner().message().to_string(),
        }
    })
}

fn validate(_path: &Path, raw: raw::RawRuntime) -> Result<RuntimeConfig, FieldError> {
    let line_id = raw.line.id;
    if line_id.is_empty()
        || line_id.len() > 32
        || !line_id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(FieldError::new(
            "line.id",
            format!("must be 1–32 characters of [A-Za-z0-9_-], got {line_id:?}"),
        ));
    }
    let zones = check::int_in_range("line.zones", raw.line.zones, 1, MAX_ZONES as i64)? as usize;
    let lanes = check::int_in_range("line.lanes", raw.line.lanes, 1, MAX_LANES as i64)? as usize;
    if lanes < zones {
        return Err(FieldError::new(
            "line.lanes",
            format!("must be at least line.zones ({zones}), got {lanes}"),
        ));
    }

    let s = &raw.scheduler;
    let period_ms = check::in_range(
        "scheduler.period_ms",
        s.period_ms,
        f64::MIN_POSITIVE,
        10_000.0,
    )
    .map_err(|_| {
        FieldError::new(
            "scheduler.period_ms",
            format!(
                "must be a positive number (at most 10000), got {}",
                s.period_ms
            ),
        )
    })?;
    let scheduler = SchedulerConfig {
        period: Duration::from_secs_f64(period_ms / 1000.0),
        overrun_limit: check::int_in_range(
            "scheduler.overrun_limit",
            s.overrun_limit,
            1,
            1_000_000,
        )? as u32,
        stats_publish_every: check::int_in_range(
            "scheduler.stats_publish_every",
            s.stats_publish_every,
            1,
            1_000_000,
        )? as u64,
    };

    let priority = match check::int_in_range("rt.priority", raw.rt.priority, 0, 99)? {
        0 => None,
        p => Some(p as i32),
    };
    let mut cpu_affinity = Vec::new();
    for (i, &c) in raw.rt.cpu_affinity.iter().enumerate() {
        cpu_affinity
            .push(check::int_in_range(&format!("rt.cpu_affinity[{i}]"), c, 0, 1023)? as usize);
    }
    let rt = RtConfig {
        mlockall: raw.rt.mlockall,
        priority,
        cpu_affinity,
    };

    let t = &raw.tasks;
    let tasks = [
        task("tasks.gauge_ingest", &t.gauge_ingest, scheduler.period)?,
        task("tasks.lane_map", &t.lane_map, scheduler.period)?,
        task("tasks.control", &t.control, scheduler.period)?,
        task("tasks.bolt_writer", &t.bolt_writer, scheduler.period)?,
    ];

    let gauge = GaugeConfig {
        listen: addr("gauge.listen", &raw.gauge.listen)?,
        stale_timeout: Duration::from_secs_f64(check::in_range(
            "gauge.stale_timeout_s",
            raw.gauge.stale_timeout_s,
            0.001,
            3600.0,
        )?),
        malformed_alarm_count: check::int_in_range(
            "gauge.malformed_alarm_count",
            raw.gauge.malformed_alarm_count,
            0,
            1_000_000,
        )? as u64,
        malformed_alarm_window: Duration::from_secs_f64(check::in_range(
            "gauge.malformed_alarm_window_s",
            raw.gauge.malformed_alarm_window_s,
            0.001,
            86_400.0,
        )?),
    };

    let transport = match raw.can.transport.as_str() {
        "cannelloni" => CanTransport::Cannelloni(addr("can.address", &raw.can.address)?),
        "socketcan" => {
            let i = &raw.can.interface;
            if i.is_empty() || i.len() > 15 {
                return Err(FieldError::new(
                    "can.interface",
                    format!("must be a network interface name of 1–15 characters, got {i:?}"),
                ));
            }
            CanTransport::SocketCan(i.clone())
        }
        other => {
            return Err(FieldError::new(
                "can.transport",
                format!("must be \"cannelloni\" or \"socketcan\", got {other:?}"),
            ));
        }
    };
    let can = CanConfig {
        transport,
        zones_per_node: check::int_in_range("can.zones_per_node", raw.can.zones_per_node, 1, 16)?
            as u8,
        first_node_id: check::int_in_range("can.first_node_id", raw.can.first_node_id, 1, 127)?
            as u8,
    };
    let nodes = zones.div_ceil(can.zones_per_node as usize);
    if can.first_node_id as usize + nodes - 1 > 127 {
        return Err(FieldError::new(
            "can.zones_per_node",
            format!(
                "{zones} zones need {nodes} nodes from id {}, beyond CANopen's 127; raise zones_per_node",
                can.first_node_id
            ),
        ));
    }

    let writer = writer(&raw.writer, &can, zones, scheduler.period)?;
    let mut lm = raw.lanemap;
    lm.lanes = lanes;
    lm.zones = zones;
    let lanemap = filmcd_core::lanemap::LaneMapConfig::from_raw(&lm)
        .map_err(|e| FieldError::new(e.key.clone(), e.reason.clone()))?;
    // The controllers' Gr peaks where the lane map puts each zone: one map for both.
    let zone_centres = match &lanemap.zone_map {
        filmcd_core::lanemap::ZoneMap::Table(t) => Some(t.clone()),
        _ => None,
    };
    let control = control(&raw.control, zones, lanes, zone_centres, scheduler.period)?;
    let socket = raw.socket.map(socket::validate).transpose()?;
    if let Some(s) = &socket {
        // An operator limit the writer would clamp would make a manual setpoint a lie.
        let (w, m) = (writer.bolt.limits, s.manual_limits);
        if !w.contains_range(&m) {
            return Err(FieldError::new(
                "socket.manual_min_pct",
                format!(
                    "the operators' range {}..{} must lie within the writer's setpoint limits \
                     {}..{} (writer.setpoint_min_pct, writer.setpoint_max_pct)",
                    m.min_pct, m.max_pct, w.min_pct, w.max_pct
                ),
            ));
        }
    }

    Ok(RuntimeConfig {
        file: _path.to_path_buf(),
        line_id,
        zones,
        lanes,
        scheduler,
        rt,
        tasks,
        gauge,
        can,
        writer,
        lanemap,
        control,
        socket,
    })
}

/// Milliseconds → whole cycles (at least one).
fn cycles(key: &str, ms: f64, period: Duration) -> Result<u64, FieldError> {
    let ms = check::in_range(key, ms, 0.0, 86_400_000.0)?;
    Ok(((ms / 1e3) / period.as_secs_f64()).ceil().max(1.0) as u64)
}

fn writer(
    w: &raw::RawWriter,
    can: &CanConfig,
    zones: usize,
    period: Duration,
) -> Result<WriterConfig, FieldError> {
    let c32 = |key: &str, ms: f64| cycles(key, ms, period).map(|c| c.min(u32::MAX as u64) as u32);
    // Checked here so the errors name this file's keys.
    check::in_range("writer.max_move_pct", w.max_move_pct, 0.01, 100.0)?;
    let limits = writer::SetpointLimits::new(
        "writer.setpoint_min_pct",
        w.setpoint_min_pct,
        w.setpoint_max_pct,
    )?;
    check::in_range(
        "writer.safe_start_pct",
        w.safe_start_pct,
        limits.min_pct,
        limits.max_pct,
    )?;
    let bolt = writer::BoltWriterConfigRaw {
        zones,
        zones_per_node: can.zones_per_node as usize,
        first_node_id: can.first_node_id,
        max_move_pct_per_write: w.max_move_pct,
        write_every_cycles: c32("writer.write_period_ms", w.write_period_ms)?,
        heartbeat_timeout_cycles: c32("writer.heartbeat_timeout_ms", w.heartbeat_timeout_ms)?,
        startup_timeout_cycles: c32("writer.startup_timeout_ms", w.startup_timeout_ms)?,
        reconnect_backoff_min_cycles: c32(
            "writer.reconnect_backoff_min_ms",
            w.reconnect_backoff_min_ms,
        )?,
        reconnect_backoff_max_cycles: c32(
            "writer.reconnect_backoff_max_ms",
            w.reconnect_backoff_max_ms,
        )?,
        safe_start_pct: w.safe_start_pct,
        setpoint_min_pct: limits.min_pct,
        setpoint_max_pct: limits.max_pct,
    }
    .validate("writer")
    .map_err(|e| FieldError::new(e.key.clone(), e.reason.clone()))?;
    let connect_ms = check::in_range(
        "writer.connect_timeout_ms",
        w.connect_timeout_ms,
        0.1,
        10_000.0,
    )?;
    Ok(WriterConfig {
        bolt,
        control_timeout_cycles: cycles("writer.control_timeout_ms", w.control_timeout_ms, period)?,
        connect_timeout: Duration::from_secs_f64(connect_ms / 1e3),
    })
}

fn control(
    c: &raw::RawControl,
    zones: usize,
    lanes: usize,
    zone_centres: Option<Vec<f64>>,
    period: Duration,
) -> Result<ControlConfig, FieldError> {
    let controller = ControllerKind::from_name(&c.controller).ok_or_else(|| {
        FieldError::new(
            "control.controller",
            format!("must be \"imc\" or \"industrial\", got {:?}", c.controller),
        )
    })?;
    let edge_zones = check::int_in_range(
        "control.edge_zones",
        c.edge_zones,
        0,
        (zones as i64 - 1) / 2,
    )? as usize;
    let mut disabled_zones = Vec::with_capacity(c.disabled_zones.len());
    for (i, &z) in c.disabled_zones.iter().enumerate() {
        let key = format!("control.disabled_zones[{i}]");
        let z = check::int_in_range(&key, z, 1, zones as i64)? as usize - 1;
        if disabled_zones.contains(&z) {
            return Err(FieldError::new(
                key,
                format!("zone {} is listed twice", z + 1),
            ));
        }
        disabled_zones.push(z);
    }
    let m = &c.model;
    let model = filmcd_core::control::ControlModel {
        zones,
        lanes,
        kp: m.kp,
        sigma2: m.sigma2,
        lanes_per_zone: m.lanes_per_zone,
        centre_offset: m.centre_offset,
        alpha: m.alpha,
        delay: check::int_in_range("control.model.delay", m.delay, 1, 1000)? as usize,
        zone_centres,
    };
    let prefixed = |e: filmcd_core::control::ConfigError| {
        let text = e.to_string();
        match text.split_once(": ") {
            Some((key, reason)) => FieldError::new(format!("control.{key}"), reason),
            None => FieldError::new("control", text),
        }
    };
    model.validate().map_err(prefixed)?;
    c.industrial.validate().map_err(prefixed)?;
    c.imc.validate().map_err(prefixed)?;
    Ok(ControlConfig {
        controller,
        edge_zones,
        disabled_zones,
        due_cycles: cycles("control.solve_deadline_ms", c.solve_deadline_ms, period)?,
        model,
        industrial: c.industrial,
        imc: c.imc,
    })
}

fn task(key: &str, t: &raw::RawTask, period: Duration) -> Result<TaskConfig, FieldError> {
    let divisor = check::int_in_range(&format!("{key}.divisor"), t.divisor, 1, 1_000_000)? as u64;
    let budget_ms = check::positive(&format!("{key}.budget_ms"), t.budget_ms)?;
    let budget = Duration::from_secs_f64(budget_ms / 1000.0);
    if budget > period {
        return Err(FieldError::new(
            format!("{key}.budget_ms"),
            format!(
                "must not exceed scheduler.period_ms ({}), got {budget_ms}",
                period.as_secs_f64() * 1e3
            ),
        ));
    }
    let placement = match t.process.as_str() {
        "local" => Placement::Local,
        "external" => Placement::External,
        other => {
            return Err(FieldError::new(
                format!("{key}.process"),
                format!("must be \"local\" or \"external\", got {other:?}"),
            ));
        }
    };
    Ok(TaskConfig {
        divisor,
        budget,
        placement,
    })
}

fn addr(key: &str, s: &str) -> Result<SocketAddr, FieldError> {
    s.parse().map_err(|_| {
        FieldError::new(
            key,
            format!("must be an IP address and port like 127.0.0.1:47800, got {s:?}"),
        )
    })
}
