//! Scenarios: disturbances and faults injected at given process times (thesis §5.3 simulations
//! 1–3 and the faults of §6.3), read from `runtime-config/scenarios/*.toml`.
//!
//! File format: top-level `name`, `description`, `seed`, then `[[event]]` tables each with a
//! `kind`, `start_s` (default 0) and optional `end_s` (default: for ever), plus per kind:
//! - `mass-flow-variation`, `speed-variation`: `amplitude_pct`, `hold_s` — a seeded random
//!   multiplier within ±amplitude, linear between knots every `hold_s` seconds (thesis §5.3.2–3);
//! - `stuck-bolt`: `bolt` (1-based die bolt number): the zone keeps its last applied output;
//! - `dead-element`: `bolt`: the heater reports and applies its output normally, but no heat
//!   reaches the die (a failed element): the zone acts as if at 0 % output, so the profile
//!   changes at once by the zone's whole output (die-response line only);
//! - `cd-step`: `bolt`, `amplitude_pct`: a CD disturbance step shaped like that bolt's own
//!   response (peak `amplitude_pct` % of mean thickness), so the loop asks the bolt and its
//!   neighbours to move (die-response line only);
//! - `silent-node`: `node_id` (the CAN node id): that heater node sends nothing;
//! - `heater-fault`: `bolt`, `fault` (`over-temperature` or `open-circuit`): the zone's heater
//!   node reports the fault by a CiA 301 emergency message at `start_s` and in the zone's status
//!   fault bits, and sends the error reset at `end_s` (a report only: combine it with
//!   `dead-element` for the film to lose the element too);
//! - `gauge-bias`: `bias_pct`: the gauge reads (1 + bias/100) × the true thickness;
//! - `scan-gap`: the gauge stops scanning between `start_s` and `end_s` (required);
//! - `gauge-traverse-reset`: the gauge reboots at `start_s` (no `end_s`): from its next traverse
//!   its traverse counter and its datagram counter start again from 0;
//! - `line-stop` (`end_s` required), optional `speed_pct`: the line stops (the PLC reports not
//!   running, the gauge parks off the sheet and sends nothing) and restarts at `end_s`, at
//!   `speed_pct` % faster (or slower, negative) than before from then on;
//! - `sheet-break` (`end_s` required): the sheet breaks (the PLC's sheet-break bit; the gauge
//!   scans on and measures no sheet) until it is threaded again at `end_s`;
//! - `gauge-parked` (`end_s` required): the gauge head parks off the sheet (standardising),
//!   the PLC reports it, no samples;
//! - `speed-ramp` (`end_s` required), `amplitude_pct` in [−50, 50]: the line speed ramps
//!   linearly by that much between `start_s` and `end_s` and stays there (thickness ∝ 1/speed);
//! - `grade-change` (`end_s` required), `speed_pct` in [−70, 50]: the whole line — casting drum
//!   and fast nip together, the draw unchanged — ramps linearly by that much between `start_s`
//!   and `end_s` and stays there; the mass flow stays, so the film thickens as the line slows
//!   (SC1's grade to SC2's: `speed_pct = -68.4`). The line PLC's speed follows;
//! - `silent-node` with the line PLC's `node_id` silences the PLC (`line-signal-lost`).

use std::path::Path;

use serde::Deserialize;

use crate::heaters::HeaterFault;

/// Why a scenario file was refused: always names the file, and the key path where it can.
pub type ScenarioError = crate::file::FileError;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    event: Vec<RawEvent>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEvent {
    kind: String,
    start_s: Option<f64>,
    end_s: Option<f64>,
    amplitude_pct: Option<f64>,
    hold_s: Option<f64>,
    bolt: Option<i64>,
    node_id: Option<i64>,
    bias_pct: Option<f64>,
    fault: Option<String>,
    speed_pct: Option<f64>,
}

/// What an event does while it is active.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EventKind {
    MassFlowVariation {
        amplitude_pct: f64,
        hold_s: f64,
    },
    SpeedVariation {
        amplitude_pct: f64,
        hold_s: f64,
    },
    /// Zone index, 0-based (the file's `bolt` − 1).
    StuckBolt {
        zone: usize,
    },
    /// Zone index, 0-based.
    DeadElement {
        zone: usize,
    },
    /// Zone index, 0-based, and the peak of the step, %.
    CdStep {
        zone: usize,
        amplitude_pct: f64,
    },
    SilentNode {
        node_id: u32,
    },
    /// Zone index, 0-based, and what its heater node reports.
    HeaterFault {
        zone: usize,
        fault: HeaterFault,
    },
    GaugeBias {
        bias_pct: f64,
    },
    ScanGap,
    GaugeTraverseReset,
    /// The speed after the restart, % change from before.
    LineStop {
        restart_speed_pct: f64,
    },
    SheetBreak,
    GaugeParked,
    /// Speed change reached at `end_s`, %.
    SpeedRamp {
        amplitude_pct: f64,
    },
    /// The whole line's speed change reached at `end_s`, %.
    GradeChange {
        speed_pct: f64,
    },
}

/// One disturbance or fault, active over `start_s <= t < end_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    pub kind: EventKind,
    pub start_s: f64,
    pub end_s: f64,
}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    pub seed: u64,
    pub events: Vec<Event>,
}

/// What applies at one process time. Reuse one with [`Scenario::active_at_into`] on the cycle path.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioState {
    /// Multiplier on the die's mass flow (1 = nominal).
    pub mass_flow_multiplier: f64,
    /// Multiplier on the fast-nip roll speed (1 = nominal); thickness goes as 1/speed.
    pub speed_multiplier: f64,
    /// Multiplier on the whole line's speed, casting drum and fast nip (`grade-change`).
    pub line_speed_multiplier: f64,
    /// Zones (0-based) whose bolts are stuck.
    pub stuck_zones: Vec<usize>,
    /// Zones (0-based) whose heater element is dead.
    pub dead_zones: Vec<usize>,
    /// CD disturbance steps in force: (zone, peak %), shaped like the zone's response.
    pub cd_steps: Vec<(usize, f64)>,
    /// CAN node ids of heater nodes that are silent.
    pub silent_nodes: Vec<u32>,
    /// Zones (0-based) whose heater node reports a heater fault, and which.
    pub heater_faults: Vec<(usize, HeaterFault)>,
    /// Gauge reading bias, % of the true thickness.
    pub gauge_bias_pct: f64,
    /// The gauge is not scanning.
    pub scan_gap: bool,
    /// Gauge reboots due so far (`gauge-traverse-reset` events started): one-shot events are
    /// counted, so the plant acts on each once however its steps fall.
    pub gauge_traverse_resets: u32,
    /// The line PLC's picture (`line-stop`, `sheet-break`, `gauge-parked`).
    pub line_running: bool,
    pub sheet_break: bool,
    pub gauge_parked: bool,
}

impl Default for ScenarioState {
    fn default() -> Self {
        Self {
            mass_flow_multiplier: 1.0,
            speed_multiplier: 1.0,
            line_speed_multiplier: 1.0,
            stuck_zones: Vec::new(),
            cd_steps: Vec::new(),
            dead_zones: Vec::new(),
            silent_nodes: Vec::new(),
            heater_faults: Vec::new(),
            gauge_bias_pct: 0.0,
            scan_gap: false,
            gauge_traverse_resets: 0,
            line_running: true,
            sheet_break: false,
            gauge_parked: false,
        }
    }
}

impl Scenario {
    /// Read and validate a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ScenarioError> {
        crate::file::read(path.as_ref(), Self::parse)
    }

    /// Parse and validate scenario text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, ScenarioError> {
        crate::file::parse(text, file, |raw: RawScenario| {
            let events = raw
                .event
                .iter()
                .enumerate()
                .map(|(i, e)| {
                    validate_event(e).map_err(|(key, reason)| (format!("event[{i}].{key}"), reason))
                })
                .collect::<Result<Vec<_>, _>>()?;
            Ok(Self {
                name: raw.name,
                description: raw.description,
                seed: raw.seed,
                events,
            })
        })
    }

    /// A fresh state sized for this scenario, to pass to [`Scenario::active_at_into`].
    pub fn new_state(&self) -> ScenarioState {
        ScenarioState {
            stuck_zones: Vec::with_capacity(self.events.len()),
            cd_steps: Vec::with_capacity(self.events.len()),
            dead_zones: Vec::with_capacity(self.events.len()),
            silent_nodes: Vec::with_capacity(self.events.len()),
            heater_faults: Vec::with_capacity(self.events.len()),
            ..ScenarioState::default()
        }
    }

    /// What applies at process time `t_s`.
    pub fn active_at(&self, t_s: f64) -> ScenarioState {
        let mut state = self.new_state();
        self.active_at_into(t_s, &mut state);
        state
    }

    /// As [`Scenario::active_at`] into a state from [`Scenario::new_state`]; does not allocate.
    pub fn active_at_into(&self, t_s: f64, out: &mut ScenarioState) {
        out.mass_flow_multiplier = 1.0;
        out.speed_multiplier = 1.0;
        out.line_speed_multiplier = 1.0;
        out.stuck_zones.clear();
        out.cd_steps.clear();
        out.dead_zones.clear();
        out.silent_nodes.clear();
        out.heater_faults.clear();
        out.gauge_bias_pct = 0.0;
        out.scan_gap = false;
        out.gauge_traverse_resets = 0;
        out.line_running = true;
        out.sheet_break = false;
        out.gauge_parked = false;
        for (i, e) in self.events.iter().enumerate() {
            // Speed changes that outlast their event: a ramp's end value, a restart's speed.
            match e.kind {
                EventKind::SpeedRamp { amplitude_pct } if t_s >= e.start_s => {
                    let frac = ((t_s - e.start_s) / (e.end_s - e.start_s)).min(1.0);
                    out.speed_multiplier *= 1.0 + amplitude_pct / 100.0 * frac;
                }
                EventKind::GradeChange { speed_pct } if t_s >= e.start_s => {
                    let frac = ((t_s - e.start_s) / (e.end_s - e.start_s)).min(1.0);
                    out.line_speed_multiplier *= 1.0 + speed_pct / 100.0 * frac;
                }
                EventKind::LineStop { restart_speed_pct } if t_s >= e.end_s => {
                    out.speed_multiplier *= 1.0 + restart_speed_pct / 100.0;
                }
                _ => {}
            }
            if !(t_s >= e.start_s && t_s < e.end_s) {
                continue;
            }
            let stream = self.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ i as u64;
            match e.kind {
                EventKind::MassFlowVariation {
                    amplitude_pct,
                    hold_s,
                } => {
                    out.mass_flow_multiplier *= 1.0
                        + amplitude_pct / 100.0 * random_walk(stream, (t_s - e.start_s) / hold_s);
                }
                EventKind::SpeedVariation {
                    amplitude_pct,
                    hold_s,
                } => {
                    out.speed_multiplier *= 1.0
                        + amplitude_pct / 100.0 * random_walk(stream, (t_s - e.start_s) / hold_s);
                }
                EventKind::StuckBolt { zone } => push_unique(&mut out.stuck_zones, zone),
                EventKind::DeadElement { zone } => push_unique(&mut out.dead_zones, zone),
                EventKind::CdStep {
                    zone,
                    amplitude_pct,
                } => out.cd_steps.push((zone, amplitude_pct)),
                EventKind::SilentNode { node_id } => push_unique(&mut out.silent_nodes, node_id),
                // One fault per zone: the first event in force names it.
                EventKind::HeaterFault { zone, fault } => {
                    if !out.heater_faults.iter().any(|&(z, _)| z == zone) {
                        out.heater_faults.push((zone, fault));
                    }
                }
                EventKind::GaugeBias { bias_pct } => out.gauge_bias_pct += bias_pct,
                EventKind::ScanGap => out.scan_gap = true,
                EventKind::GaugeTraverseReset => out.gauge_traverse_resets += 1,
                EventKind::LineStop { .. } => out.line_running = false,
                EventKind::SheetBreak => out.sheet_break = true,
                EventKind::GaugeParked => out.gauge_parked = true,
                EventKind::SpeedRamp { .. } | EventKind::GradeChange { .. } => {}
            }
        }
    }
}

fn push_unique<T: PartialEq>(v: &mut Vec<T>, x: T) {
    if !v.contains(&x) {
        v.push(x);
    }
}

/// A value in [−1, 1] at knot-time `k` (knots at whole numbers, linear between), from a hash of
/// (stream, knot) so any time can be asked for without state.
fn random_walk(stream: u64, k: f64) -> f64 {
    let i = k.floor();
    let frac = k - i;
    let knot = |n: f64| {
        let mut z = stream ^ (n as u64).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        // splitmix64 finaliser
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    knot(i) * (1.0 - frac) + knot(i + 1.0) * frac
}

type KeyReason = (&'static str, String);

fn validate_event(e: &RawEvent) -> Result<Event, KeyReason> {
    let start_s = e.start_s.unwrap_or(0.0);
    if !(start_s.is_finite() && start_s >= 0.0) {
        return Err((
            "start_s",
            format!("must be a finite number >= 0, got {start_s}"),
        ));
    }
    let end_s = match e.end_s {
        None => f64::INFINITY,
        Some(end) if end.is_finite() && end > start_s => end,
        Some(end) => {
            return Err((
                "end_s",
                format!("must be a finite number > start_s ({start_s}), got {end}"),
            ));
        }
    };
    let allowed: &[&str] = match e.kind.as_str() {
        "mass-flow-variation" | "speed-variation" => &["amplitude_pct", "hold_s"],
        "stuck-bolt" | "dead-element" => &["bolt"],
        "cd-step" => &["bolt", "amplitude_pct"],
        "silent-node" => &["node_id"],
        "heater-fault" => &["bolt", "fault"],
        "gauge-bias" => &["bias_pct"],
        "scan-gap" | "gauge-traverse-reset" | "sheet-break" | "gauge-parked" => &[],
        "line-stop" => &["speed_pct"],
        "speed-ramp" => &["amplitude_pct"],
        "grade-change" => &["speed_pct"],
        other => {
            return Err((
                "kind",
                format!(
                    "unknown kind {other:?}; expected one of mass-flow-variation, speed-variation, stuck-bolt, dead-element, cd-step, silent-node, heater-fault, gauge-bias, scan-gap, gauge-traverse-reset, line-stop, sheet-break, gauge-parked, speed-ramp, grade-change"
                ),
            ));
        }
    };
    let given = [
        ("amplitude_pct", e.amplitude_pct.is_some()),
        ("hold_s", e.hold_s.is_some()),
        ("bolt", e.bolt.is_some()),
        ("node_id", e.node_id.is_some()),
        ("bias_pct", e.bias_pct.is_some()),
        ("fault", e.fault.is_some()),
        ("speed_pct", e.speed_pct.is_some()),
    ];
    if let Some((key, _)) = given.iter().find(|(k, set)| *set && !allowed.contains(k)) {
        return Err((key, format!("not used by kind {:?}", e.kind)));
    }
    let kind = match e.kind.as_str() {
        "mass-flow-variation" | "speed-variation" => {
            let amplitude_pct = required(e.amplitude_pct, "amplitude_pct", &e.kind)?;
            if !(amplitude_pct.is_finite() && amplitude_pct > 0.0 && amplitude_pct <= 50.0) {
                return Err((
                    "amplitude_pct",
                    format!("must be a number in (0, 50], got {amplitude_pct}"),
                ));
            }
            let hold_s = required(e.hold_s, "hold_s", &e.kind)?;
            if !(hold_s.is_finite() && hold_s > 0.0) {
                return Err(("hold_s", format!("must be a positive number, got {hold_s}")));
            }
            if e.kind == "mass-flow-variation" {
                EventKind::MassFlowVariation {
                    amplitude_pct,
                    hold_s,
                }
            } else {
                EventKind::SpeedVariation {
                    amplitude_pct,
                    hold_s,
                }
            }
        }
        "stuck-bolt" | "dead-element" => {
            let bolt = required(e.bolt, "bolt", &e.kind)?;
            if bolt < 1 {
                return Err((
                    "bolt",
                    format!("must be a die bolt number >= 1 (1-based), got {bolt}"),
                ));
            }
            let zone = (bolt - 1) as usize;
            if e.kind == "stuck-bolt" {
                EventKind::StuckBolt { zone }
            } else {
                EventKind::DeadElement { zone }
            }
        }
        "cd-step" => {
            let bolt = required(e.bolt, "bolt", &e.kind)?;
            if bolt < 1 {
                return Err((
                    "bolt",
                    format!("must be a die bolt number >= 1 (1-based), got {bolt}"),
                ));
            }
            let amplitude_pct = required(e.amplitude_pct, "amplitude_pct", &e.kind)?;
            if !(amplitude_pct.is_finite() && amplitude_pct != 0.0 && amplitude_pct.abs() <= 20.0) {
                return Err((
                    "amplitude_pct",
                    format!("must be a non-zero number in [-20, 20], got {amplitude_pct}"),
                ));
            }
            EventKind::CdStep {
                zone: (bolt - 1) as usize,
                amplitude_pct,
            }
        }
        "silent-node" => {
            let node_id = required(e.node_id, "node_id", &e.kind)?;
            let node_id = u32::try_from(node_id).map_err(|_| {
                (
                    "node_id",
                    format!("must be a CAN node id >= 0, got {node_id}"),
                )
            })?;
            EventKind::SilentNode { node_id }
        }
        "heater-fault" => {
            let bolt = required(e.bolt, "bolt", &e.kind)?;
            if bolt < 1 {
                return Err((
                    "bolt",
                    format!("must be a die bolt number >= 1 (1-based), got {bolt}"),
                ));
            }
            let fault = match required(e.fault.as_deref(), "fault", &e.kind)? {
                "over-temperature" => HeaterFault::OverTemperature,
                "open-circuit" => HeaterFault::OpenCircuit,
                other => {
                    return Err((
                        "fault",
                        format!(
                            "unknown fault {other:?}; expected over-temperature or open-circuit"
                        ),
                    ));
                }
            };
            EventKind::HeaterFault {
                zone: (bolt - 1) as usize,
                fault,
            }
        }
        "gauge-bias" => {
            let bias_pct = required(e.bias_pct, "bias_pct", &e.kind)?;
            if !(bias_pct.is_finite() && bias_pct.abs() <= 50.0) {
                return Err((
                    "bias_pct",
                    format!("must be a number in [-50, 50], got {bias_pct}"),
                ));
            }
            EventKind::GaugeBias { bias_pct }
        }
        "line-stop" | "sheet-break" | "gauge-parked" | "speed-ramp" | "grade-change"
            if e.end_s.is_none() =>
        {
            return Err(("end_s", format!("required for kind {:?}", e.kind)));
        }
        "line-stop" => {
            let restart_speed_pct = e.speed_pct.unwrap_or(0.0);
            if !(restart_speed_pct.is_finite() && restart_speed_pct.abs() <= 50.0) {
                return Err((
                    "speed_pct",
                    format!("must be a number in [-50, 50], got {restart_speed_pct}"),
                ));
            }
            EventKind::LineStop { restart_speed_pct }
        }
        "sheet-break" => EventKind::SheetBreak,
        "gauge-parked" => EventKind::GaugeParked,
        "speed-ramp" => {
            let amplitude_pct = required(e.amplitude_pct, "amplitude_pct", &e.kind)?;
            if !(amplitude_pct.is_finite() && amplitude_pct != 0.0 && amplitude_pct.abs() <= 50.0) {
                return Err((
                    "amplitude_pct",
                    format!("must be a non-zero number in [-50, 50], got {amplitude_pct}"),
                ));
            }
            EventKind::SpeedRamp { amplitude_pct }
        }
        "grade-change" => {
            let speed_pct = required(e.speed_pct, "speed_pct", &e.kind)?;
            if !(speed_pct.is_finite() && speed_pct != 0.0 && (-70.0..=50.0).contains(&speed_pct)) {
                return Err((
                    "speed_pct",
                    format!("must be a non-zero number in [-70, 50], got {speed_pct}"),
                ));
            }
            EventKind::GradeChange { speed_pct }
        }
        "gauge-traverse-reset" => {
            if e.end_s.is_some() {
                return Err((
                    "end_s",
                    "not used by kind \"gauge-traverse-reset\" (a reboot happens at start_s)"
                        .to_string(),
                ));
            }
            EventKind::GaugeTraverseReset
        }
        _ => {
            if e.end_s.is_none() {
                return Err((
                    "end_s",
                    "required for kind \"scan-gap\" (a gap must end)".to_string(),
                ));
            }
            EventKind::ScanGap
        }
    };
    Ok(Event {
        kind,
        start_s,
        end_s,
    })
}

fn required<T>(v: Option<T>, key: &'static str, kind: &str) -> Result<T, KeyReason> {
    v.ok_or((key, format!("required for kind {kind:?}")))
}
