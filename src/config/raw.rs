//! Stage one of configuration: the file as written. Every struct rejects unknown keys, so a typo
//! is an error rather than a silently ignored setting. Defaults live here, once per key; the
//! shipped `runtime-config/line.toml` documents each of them.

use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRuntime {
    pub line: RawLine,
    #[serde(default)]
    pub scheduler: RawScheduler,
    #[serde(default)]
    pub rt: RawRt,
    #[serde(default)]
    pub tasks: RawTasks,
    #[serde(default)]
    pub gauge: RawGauge,
    #[serde(default)]
    pub can: RawCan,
    #[serde(default)]
    pub writer: RawWriter,
    #[serde(default)]
    pub lanemap: filmcd_core::lanemap::LaneMapConfigRaw,
    #[serde(default)]
    pub control: RawControl,
    /// The operator control socket; absent = no socket (tests, task processes).
    pub socket: Option<super::socket::RawSocket>,
    /// The web HMI; absent or `enabled = false` = no HMI.
    pub hmi: Option<super::hmi::RawHmi>,
    /// The embedded historian; absent or `enabled = false` = no history.
    pub historian: Option<super::historian::RawHistorian>,
    /// Sparkplug B over MQTT; absent or `enabled = false` = not published.
    pub sparkplug: Option<super::sparkplug::RawSparkplug>,
    /// The OPC UA server; absent or `enabled = false` = none.
    pub opcua: Option<super::opcua::RawOpcua>,
    /// The line's signals (state, speed); absent = none, the line is taken as running.
    #[serde(default)]
    pub line_signals: super::line_signals::RawLineSignals,
    /// Product recipes; absent or `dir = ""` = none.
    #[serde(default)]
    pub recipes: super::recipe::RawRecipes,
    /// The fault monitor; absent or without `design_file` = no monitor.
    #[serde(default)]
    pub fdd: super::fdd::RawFdd,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLine {
    pub id: String,
    #[serde(default = "d_zones")]
    pub zones: i64,
    #[serde(default = "d_lanes")]
    pub lanes: i64,
}
fn d_zones() -> i64 {
    49
}
fn d_lanes() -> i64 {
    245
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawScheduler {
    pub period_ms: f64,
    pub overrun_limit: i64,
    pub stats_publish_every: i64,
}
impl Default for RawScheduler {
    fn default() -> Self {
        Self {
            period_ms: 10.0,
            overrun_limit: 5,
            stats_publish_every: 100,
        }
    }
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RawRt {
    pub mlockall: bool,
    pub priority: i64,
    pub cpu_affinity: Vec<i64>,
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RawTasks {
    pub gauge_ingest: RawTask,
    pub lane_map: RawTask,
    pub control: RawTask,
    pub bolt_writer: RawTask,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawTask {
    pub divisor: i64,
    pub budget_ms: f64,
    pub process: String,
}
impl Default for RawTask {
    fn default() -> Self {
        Self {
            divisor: 1,
            budget_ms: 2.0,
            process: "local".into(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawGauge {
    pub listen: String,
    pub stale_timeout_s: f64,
    pub malformed_alarm_count: i64,
    pub malformed_alarm_window_s: f64,
    pub source: String,
    pub traverse_resync_count: i64,
    pub traverse_jump_max: i64,
    pub no_traverse_timeout_s: f64,
}
impl Default for RawGauge {
    fn default() -> Self {
        Self {
            listen: "127.0.0.1:47800".into(),
            stale_timeout_s: 5.0,
            malformed_alarm_count: 10,
            malformed_alarm_window_s: 60.0,
            source: "127.0.0.1".into(),
            traverse_resync_count: 3,
            traverse_jump_max: 1000,
            no_traverse_timeout_s: 120.0,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawCan {
    pub transport: String,
    pub address: String,
    pub interface: String,
    pub zones_per_node: i64,
    pub first_node_id: i64,
}
impl Default for RawCan {
    fn default() -> Self {
        Self {
            transport: "cannelloni".into(),
            address: "127.0.0.1:20000".into(),
            interface: "can0".into(),
            zones_per_node: 8,
            first_node_id: 1,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawWriter {
    pub max_move_pct: f64,
    pub write_period_ms: f64,
    pub control_timeout_ms: f64,
    pub heartbeat_timeout_ms: f64,
    pub startup_timeout_ms: f64,
    pub reconnect_backoff_min_ms: f64,
    pub reconnect_backoff_max_ms: f64,
    pub safe_start_pct: f64,
    pub connect_timeout_ms: f64,
    pub setpoint_min_pct: f64,
    pub setpoint_max_pct: f64,
    pub readback_deadband_pct: f64,
    pub readback_alarm_ms: f64,
    pub saturation_band_pct: f64,
    pub saturated_alarm_ms: f64,
}
impl Default for RawWriter {
    fn default() -> Self {
        Self {
            max_move_pct: 5.0,
            write_period_ms: 100.0,
            control_timeout_ms: 500.0,
            heartbeat_timeout_ms: 1000.0,
            startup_timeout_ms: 2000.0,
            reconnect_backoff_min_ms: 100.0,
            reconnect_backoff_max_ms: 2000.0,
            safe_start_pct: 50.0,
            connect_timeout_ms: 5.0,
            setpoint_min_pct: 0.0,
            setpoint_max_pct: 100.0,
            readback_deadband_pct: 3.0,
            readback_alarm_ms: 30_000.0,
            saturation_band_pct: 0.5,
            saturated_alarm_ms: 60_000.0,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawControl {
    pub controller: String,
    pub edge_zones: i64,
    /// Zones (1-based) taken out of service: held at their applied value, refused to operators.
    pub disabled_zones: Vec<i64>,
    pub solve_deadline_ms: f64,
    /// A model file from `filmcd ident bump` whose `[control.model]` (and `[lanemap]
    /// zone_centre_lanes`) replace this file's; relative paths are from this file's folder.
    pub model_file: Option<String>,
    /// The controllers' internal model (thesis Eq. 5.1–5.2); zones and lanes come from `[line]`.
    pub model: filmcd_core::control::ModelSection,
    pub industrial: filmcd_core::control::IndustrialTuning,
    pub imc: filmcd_core::control::ImcTuning,
    /// `[control.observer]` (validated in `config::observer`).
    pub observer: super::observer::RawObserver,
    /// `[control.schedule]`: the model's delay and centre table by line speed.
    pub schedule: super::schedule::RawSchedule,
}

impl Default for RawControl {
    fn default() -> Self {
        Self {
            controller: "imc".into(),
            edge_zones: 1,
            disabled_zones: Vec::new(),
            solve_deadline_ms: 500.0,
            model_file: None,
            model: filmcd_core::control::ModelSection::default(),
            industrial: filmcd_core::control::IndustrialTuning {
                k: 0.15,
                beta: 0.7,
                gamma: 0.05,
                mu: 0.02,
            },
            imc: filmcd_core::control::ImcTuning {
                operating_mean_pct: 50.0,
                max_move_pct: Some(5.0),
                bending_limit_pct: None,
                filter_beta: 0.9,
                max_iter: 100,
                time_limit_ms: 200.0,
            },
            observer: Default::default(),
            schedule: super::schedule::RawSchedule::default(),
        }
    }
}
