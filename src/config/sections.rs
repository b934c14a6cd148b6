//! Validation of each section of the runtime config: raw values in, typed values out, every
//! error naming its key. `validate` in the parent module calls these in turn.

use filmcd_core::fdd::device::DeviceLimits;
use std::net::SocketAddr;
use std::time::Duration;

use super::*;

pub(super) fn line(l: &raw::RawLine) -> Result<(String, usize, usize), FieldError> {
    let line_id = l.id.clone();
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
    let zones = check::int_in_range("line.zones", l.zones, 1, MAX_ZONES as i64)? as usize;
    let lanes = check::int_in_range("line.lanes", l.lanes, 1, MAX_LANES as i64)? as usize;
    if lanes < zones {
        return Err(FieldError::new(
            "line.lanes",
            format!("must be at least line.zones ({zones}), got {lanes}"),
        ));
    }

    Ok((line_id, zones, lanes))
}

pub(super) fn scheduler(s: &raw::RawScheduler) -> Result<SchedulerConfig, FieldError> {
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
    Ok(SchedulerConfig {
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
    })
}

pub(super) fn rt(r: &raw::RawRt) -> Result<RtConfig, FieldError> {
    let priority = match check::int_in_range("rt.priority", r.priority, 0, 99)? {
        0 => None,
        p => Some(p as i32),
    };
    let mut cpu_affinity = Vec::new();
    for (i, &c) in r.cpu_affinity.iter().enumerate() {
        cpu_affinity
            .push(check::int_in_range(&format!("rt.cpu_affinity[{i}]"), c, 0, 1023)? as usize);
    }
    Ok(RtConfig {
        mlockall: r.mlockall,
        priority,
        cpu_affinity,
    })
}

pub(super) fn tasks(t: &raw::RawTasks, period: Duration) -> Result<[TaskConfig; 4], FieldError> {
    Ok([
        task("tasks.gauge_ingest", &t.gauge_ingest, period)?,
        task("tasks.lane_map", &t.lane_map, period)?,
        task("tasks.control", &t.control, period)?,
        task("tasks.bolt_writer", &t.bolt_writer, period)?,
    ])
}

pub(super) fn gauge(g: &raw::RawGauge) -> Result<GaugeConfig, FieldError> {
    Ok(GaugeConfig {
        listen: addr("gauge.listen", &g.listen)?,
        stale_timeout: Duration::from_secs_f64(check::in_range(
            "gauge.stale_timeout_s",
            g.stale_timeout_s,
            0.001,
            3600.0,
        )?),
        malformed_alarm_count: check::int_in_range(
            "gauge.malformed_alarm_count",
            g.malformed_alarm_count,
            0,
            1_000_000,
        )? as u64,
        malformed_alarm_window: Duration::from_secs_f64(check::in_range(
            "gauge.malformed_alarm_window_s",
            g.malformed_alarm_window_s,
            0.001,
            86_400.0,
        )?),
        source: gauge_source(&g.source)?,
        traverse_guard: TraverseGuard {
            resync_traverses: check::int_in_range(
                "gauge.traverse_resync_count",
                g.traverse_resync_count,
                1,
                1000,
            )? as u32,
            jump_max: check::int_in_range(
                "gauge.traverse_jump_max",
                g.traverse_jump_max,
                1,
                1_000_000,
            )? as u32,
        },
        no_traverse_timeout: Duration::from_secs_f64(check::in_range(
            "gauge.no_traverse_timeout_s",
            g.no_traverse_timeout_s,
            0.001,
            86_400.0,
        )?),
    })
}

/// `"192.0.2.7"` (any port) or `"192.0.2.7:5000"`.
fn gauge_source(s: &str) -> Result<GaugeSourceAddr, FieldError> {
    if let Ok(ip) = s.parse() {
        return Ok(GaugeSourceAddr { ip, port: None });
    }
    match s.parse::<SocketAddr>() {
        Ok(a) => Ok(GaugeSourceAddr {
            ip: a.ip(),
            port: Some(a.port()),
        }),
        Err(_) => Err(FieldError::new(
            "gauge.source",
            format!(
                "must be the gauge's IP address (127.0.0.1) or address and port (127.0.0.1:5000), got {s:?}"
            ),
        )),
    }
}

pub(super) fn can(c: &raw::RawCan, zones: usize) -> Result<CanConfig, FieldError> {
    let transport = match c.transport.as_str() {
        "cannelloni" => CanTransport::Cannelloni(addr("can.address", &c.address)?),
        "socketcan" => {
            let i = &c.interface;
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
        zones_per_node: check::int_in_range("can.zones_per_node", c.zones_per_node, 1, 16)? as u8,
        first_node_id: check::int_in_range("can.first_node_id", c.first_node_id, 1, 127)? as u8,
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
    Ok(can)
}

pub(super) fn lanemap(
    mut lm: filmcd_core::lanemap::LaneMapConfigRaw,
    zones: usize,
    lanes: usize,
) -> Result<filmcd_core::lanemap::LaneMapConfig, FieldError> {
    lm.lanes = lanes;
    lm.zones = zones;
    filmcd_core::lanemap::LaneMapConfig::from_raw(&lm)
        .map_err(|e| FieldError::new(e.key.clone(), e.reason.clone()))
}

/// `[socket]`, and the operators' manual range against the writer's hard limits.
pub(super) fn socket(
    raw: Option<socket::RawSocket>,
    writer: &WriterConfig,
) -> Result<Option<socket::SocketConfig>, FieldError> {
    let socket = raw.map(socket::validate).transpose()?;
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
    Ok(socket)
}

pub(super) fn hmi(
    raw: Option<super::hmi::RawHmi>,
    has_socket: bool,
) -> Result<Option<super::hmi::HmiConfig>, FieldError> {
    let hmi = match raw {
        Some(r) => super::hmi::validate(r)?,
        None => None,
    };
    // The HMI carries out operator actions through the control socket's checks and audit.
    if hmi.is_some() && !has_socket {
        return Err(FieldError::new(
            "hmi.enabled",
            "the HMI needs the [socket] section: its operator actions go through the control \
             socket's checks, alarm model and audit",
        ));
    }
    Ok(hmi)
}

pub(super) fn historian(
    raw: Option<super::historian::RawHistorian>,
) -> Result<Option<super::historian::HistorianConfig>, FieldError> {
    raw.map_or(Ok(None), super::historian::validate)
}

pub(super) fn sparkplug(
    raw: Option<super::sparkplug::RawSparkplug>,
    has_socket: bool,
) -> Result<Option<super::sparkplug::SparkplugConfig>, FieldError> {
    let sp = raw.map_or(Ok(None), super::sparkplug::validate)?;
    // The publisher reads the line and its alarm model through the control socket's gateway.
    if sp.is_some() && !has_socket {
        return Err(FieldError::new(
            "sparkplug.enabled",
            "Sparkplug needs the [socket] section: it publishes the line and its alarms as the \
             control socket's alarm model has them",
        ));
    }
    Ok(sp)
}

pub(super) fn opcua(
    raw: Option<super::opcua::RawOpcua>,
    has_socket: bool,
) -> Result<Option<super::opcua::OpcuaConfig>, FieldError> {
    let ua = raw.map_or(Ok(None), super::opcua::validate)?;
    // Reads and writes go through the control socket's gateway, checks and audit.
    if ua.is_some() && !has_socket {
        return Err(FieldError::new(
            "opcua.enabled",
            "the OPC UA server needs the [socket] section: its writes go through the control \
             socket's checks and audit, its values and alarms come from the socket",
        ));
    }
    Ok(ua)
}

/// Milliseconds → whole cycles (at least one).
fn cycles(key: &str, ms: f64, period: Duration) -> Result<u64, FieldError> {
    let ms = check::in_range(key, ms, 0.0, 86_400_000.0)?;
    Ok(((ms / 1e3) / period.as_secs_f64()).ceil().max(1.0) as u64)
}

pub(super) fn writer(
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
    let device = DeviceLimits {
        deadband_pct: check::in_range(
            "writer.readback_deadband_pct",
            w.readback_deadband_pct,
            0.1,
            50.0,
        )?,
        readback_after_cycles: cycles("writer.readback_alarm_ms", w.readback_alarm_ms, period)?,
        saturation_band_pct: check::in_range(
            "writer.saturation_band_pct",
            w.saturation_band_pct,
            0.0,
            10.0,
        )?,
        saturated_after_cycles: cycles("writer.saturated_alarm_ms", w.saturated_alarm_ms, period)?,
    };
    Ok(WriterConfig {
        bolt,
        control_timeout_cycles: cycles("writer.control_timeout_ms", w.control_timeout_ms, period)?,
        connect_timeout: Duration::from_secs_f64(connect_ms / 1e3),
        device,
    })
}

pub(super) fn control(
    c: &raw::RawControl,
    zones: usize,
    lanes: usize,
    zone_centres: Option<Vec<f64>>,
    period: Duration,
) -> Result<ControlConfig, FieldError> {
    let controller = ControllerKind::from_name(&c.controller).ok_or_else(|| {
        FieldError::new(
            "control.controller",
            format!(
                "must be \"imc\", \"industrial\" or \"observer\", got {:?}",
                c.controller
            ),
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
        // Set by `from_toml`: its errors name the observer file.
        observer: Default::default(),
        schedule: super::schedule::validate(&c.schedule, zones, lanes, "control.schedule")?,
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
