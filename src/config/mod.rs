//! Runtime configuration in two stages: [`raw`] is the TOML as written (unknown keys rejected),
//! [`RuntimeConfig`] is what the runtime runs on, every value range-checked.

mod control_model;
mod error;
pub mod fdd;
mod model_file;
pub mod observer;
pub mod postgres;
mod sections;
pub use control_model::parse_control_model;
pub use fdd::{FaultResponse, FddConfig, load_design, parse_design};
pub use model_file::{load_state_space, parse_state_space};
use sections::{
    can, control, gauge, historian, hmi, lanemap, line, opcua, rt, scheduler, socket, sparkplug,
    tasks, writer,
};
pub mod historian;
pub mod hmi;
pub mod line_signals;
pub mod opcua;
pub mod raw;
pub mod recipe;
pub mod schedule;
pub mod socket;
pub mod sparkplug;
pub mod writer;

pub use error::{ConfigError, FieldError, check};

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::ids::TaskId;
use crate::shm::{MAX_LANES, MAX_ZONES};
use filmcd_core::control::ControllerKind;
pub use filmcd_core::lanemap::TraverseGuard;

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
    /// Datagrams from any other sender are counted and dropped.
    pub source: GaugeSourceAddr,
    /// How the lane map follows a traverse counter that restarts or jumps.
    pub traverse_guard: TraverseGuard,
    /// Samples arriving but no traverse completing for this long raise `no-new-traverse`.
    pub no_traverse_timeout: Duration,
}

/// The one sender gauge frames are taken from: an IP address, and a port when the gauge sends
/// from a fixed one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GaugeSourceAddr {
    pub ip: std::net::IpAddr,
    pub port: Option<u16>,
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
    /// Device diagnostics (`actuator-readback`, `actuator-saturated`).
    pub device: filmcd_core::fdd::device::DeviceLimits,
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
    /// `[control.observer]`: the observer file, loaded and checked against `model`.
    pub observer: observer::ObserverConfig,
    /// `[control.schedule]`: the model's delay and centre table by line speed, if any.
    pub schedule: Option<filmcd_core::control::ModelSchedule>,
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
    pub hmi: Option<hmi::HmiConfig>,
    pub historian: Option<historian::HistorianConfig>,
    pub sparkplug: Option<sparkplug::SparkplugConfig>,
    /// `[opcua]`: the OPC UA server for SCADA.
    pub opcua: Option<opcua::OpcuaConfig>,
    /// `[line_signals]`: the line PLC's status message, and when the loop closes again.
    pub line_signals: line_signals::LineSignalsConfig,
    /// `[recipes]`: the product recipes, read and validated at start (docs/operations.md).
    pub recipes: Vec<recipe::Recipe>,
    pub fdd: FddConfig,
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
        let raw_fdd = std::mem::take(&mut raw.fdd);
        let raw_recipes = std::mem::take(&mut raw.recipes);
        let raw_observer = std::mem::take(&mut raw.control.observer);
        let mut cfg =
            validate(path, raw).map_err(|e| model_file::attribute(e, path, source.as_ref()))?;
        cfg.fdd = fdd::validate(raw_fdd, path, cfg.zones, cfg.lanes)?;
        cfg.control.observer = observer::validate(raw_observer, path, &cfg.control.model)?;
        cfg.recipes = recipe::load(&raw_recipes, cfg.zones, cfg.lanes, cfg.writer.bolt.limits)?;
        // A grade's `line_speed_m_min` needs no check here: without line signals there is no
        // line state to open, and the recipe is applied in the running loop (the folder serves
        // lines with and without a PLC).
        if cfg.line_signals.plc.is_none()
            && let Some(r) = cfg
                .recipes
                .iter()
                .find(|r| r.controllers.schedule.is_some())
        {
            return Err(FieldError::new(
                "schedule.points",
                "needs the line speed: set [line_signals] source = \"can\" in the line's config",
            )
            .in_file(&r.file));
        }
        if let Some(s) = &mut cfg.socket {
            s.recipes = cfg.recipes.clone();
            s.fdd_settle_traverses = cfg.fdd.settle_traverses;
        }
        Ok(cfg)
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

/// Validates every section in turn; each section's own function names its keys, and the
/// checks that tie sections together follow it.
fn validate(path: &Path, raw: raw::RawRuntime) -> Result<RuntimeConfig, FieldError> {
    let (line_id, zones, lanes) = line(&raw.line)?;
    let scheduler = scheduler(&raw.scheduler)?;
    let rt = rt(&raw.rt)?;
    let tasks = tasks(&raw.tasks, scheduler.period)?;
    let gauge = gauge(&raw.gauge)?;
    let can = can(&raw.can, zones)?;
    let writer = writer(&raw.writer, &can, zones, scheduler.period)?;
    let lanemap = lanemap(raw.lanemap, zones, lanes)?;
    // The controllers' Gr peaks where the lane map puts each zone: one map for both.
    let zone_centres = match &lanemap.zone_map {
        filmcd_core::lanemap::ZoneMap::Table(t) => Some(t.clone()),
        _ => None,
    };
    let control = control(&raw.control, zones, lanes, zone_centres, scheduler.period)?;
    let socket = socket(raw.socket, &writer)?;
    let hmi = hmi(raw.hmi, socket.is_some())?;
    let historian = historian(raw.historian)?;
    let sparkplug = sparkplug(raw.sparkplug, socket.is_some())?;
    let opcua = opcua(raw.opcua, socket.is_some())?;
    let line_signals = line_signals::validate(&raw.line_signals, scheduler.period)?;
    if control.schedule.is_some() && line_signals.plc.is_none() {
        // The schedule follows the PLC's speed: without it there is nothing to schedule by.
        return Err(FieldError::new(
            "control.schedule.points",
            "needs the line speed: set [line_signals] source = \"can\"",
        ));
    }
    Ok(RuntimeConfig {
        file: path.to_path_buf(),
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
        hmi,
        historian,
        sparkplug,
        opcua,
        line_signals,
        // Set by `from_toml`, like `fdd`.
        recipes: Vec::new(),
        // Set by `from_toml`: its errors name the design file.
        fdd: FddConfig::default(),
    })
}
