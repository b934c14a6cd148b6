//! The bolt-writer task: the last stage before the heaters and the authority on zone modes.
//! It takes the control task's targets, applies the operator's manual zones and holds, and
//! drives the [`BoltWriter`] on the bus. A control task silent past its timeout raises
//! `control-task-lost`: the writer holds its last setpoints and keeps its period meanwhile. It
//! holds the same way while the control task reports `controller-failed`.

use crate::alarm;
use crate::can::CanBus;
use crate::can::writer::BoltWriter;
use crate::ids::TaskId;
use crate::ipc::{Latest, Pub, Sub};
use crate::scheduler::{CycleContext, Task};
use crate::shm::{Command, FDD_BOLT, FddStatus, Setpoints, Stamp, WriterStatus};
use crate::tasks::busrec::CycleAware;
use crate::tasks::line::LineInterlock;
use filmcd_core::control::ControllerKind;
use filmcd_core::fdd::device::{DeviceLimits, DeviceMonitor, HeaterReading};
use filmcd_core::line_state::LineState;
use filmcd_core::wire::can::ControllerState;
use filmcd_core::wire::diebolt::FaultBits;
use filmcd_core::zone::{ZoneLayout, ZoneMode, ZoneState};

/// A bus the writer can tell which cycle it is in (for recording and replay).
pub trait WriterBus: CanBus + CycleAware {}
impl<T: CanBus + CycleAware> WriterBus for T {}

/// Zone modes and manual values to start with (restored from the persisted state), and the
/// configured layout (edge and disabled zones) the zone states are derived with.
#[derive(Debug, Clone, Default)]
pub struct ZoneStart {
    pub manual: Vec<Option<f64>>,
    pub layout: ZoneLayout,
    /// Start in an operator hold (the operator state was lost): every zone keeps the heaters'
    /// applied setpoint and the controller's targets are not taken until a `resume`.
    pub hold: bool,
}

/// What the writer keeps of a recipe (`config::recipe::Recipe`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecipeLimits {
    pub min_pct: f64,
    pub max_pct: f64,
    /// A grade change's line speed, m/min, and its die-to-gauge delay in traverses (the
    /// recipe's model's d; 0 without a model of its own).
    pub line_speed_m_min: Option<f64>,
    pub transport_traverses: u32,
}

pub struct WriterTask {
    writer: BoltWriter,
    bus: Box<dyn WriterBus>,
    input: Sub<Setpoints>,
    out: Pub<WriterStatus>,
    /// Raises `publish-failed` while this task's publishes keep failing.
    publish_watch: crate::ipc::PublishWatch,
    /// The newest setpoints, read where they lie in shared memory.
    setpoints: Latest<Setpoints>,
    msg: Box<WriterStatus>,
    manual: Vec<Option<f64>>,
    layout: ZoneLayout,
    zones: usize,
    control_timeout: u64,
    last_control: Option<u64>,
    first_cycle: Option<u64>,
    operator_hold: bool,
    /// The fault monitor's status, when a zone fault excludes the zone (`[fdd] response`).
    fdd_in: Option<Sub<FddStatus>>,
    fdd: Box<FddStatus>,
    last_evaluation: u64,
    /// Zones excluded by the fault monitor, until an operator puts them back in auto.
    excluded: Vec<bool>,
    /// Each zone's emergency code as last logged, so a change is logged once.
    emcy_logged: Vec<u16>,
    /// The line interlock, with `[line_signals]`: only a running line takes the targets.
    line: Option<LineInterlock>,
    /// What the writer needs of each recipe, by index; and the one in force + 1.
    recipe_limits: Vec<RecipeLimits>,
    recipe: u8,
    /// Each heater's readback and output against what it was sent (`actuator-readback`,
    /// `actuator-saturated`); `None`: not checked.
    device: Option<DeviceMonitor>,
}

impl WriterTask {
    pub fn new(
        writer: BoltWriter,
        bus: Box<dyn WriterBus>,
        input: Sub<Setpoints>,
        out: Pub<WriterStatus>,
        control_timeout: u64,
        start: ZoneStart,
    ) -> Self {
        let zones = writer.zone_map().zones();
        let mut manual = vec![None; zones];
        for (m, s) in manual.iter_mut().zip(start.manual) {
            *m = s.filter(|v| v.is_finite() && (0.0..=100.0).contains(v));
        }
        let mut msg = Box::<WriterStatus>::default();
        msg.zones = zones as u32;
        let layout = if start.layout.zones() == zones {
            start.layout
        } else {
            ZoneLayout::new(zones, 0, &[])
        };
        Self {
            writer,
            bus,
            input,
            out,
            publish_watch: Default::default(),
            setpoints: Latest::new(),
            msg,
            manual,
            layout,
            zones,
            control_timeout,
            last_control: None,
            first_cycle: None,
            operator_hold: start.hold,
            fdd_in: None,
            fdd: Box::default(),
            last_evaluation: 0,
            excluded: vec![false; zones],
            emcy_logged: vec![0; zones],
            line: None,
            recipe_limits: Vec::new(),
            recipe: 0,
            device: None,
        }
    }

    /// The device diagnostics' deadbands and times (`[writer]` in the runtime config).
    pub fn with_device_limits(mut self, limits: DeviceLimits) -> Self {
        self.device = Some(DeviceMonitor::new(self.zones, limits));
        self
    }

    /// The line's recipes' setpoint limits, by index (`LOAD_RECIPE` names one), and the one
    /// in force at start (restored from the operator state).
    pub fn with_recipes(mut self, limits: Vec<RecipeLimits>, start: Option<usize>) -> Self {
        self.recipe_limits = limits;
        if let Some(i) = start
            && let Some(r) = self.recipe_limits.get(i)
            && i < 255
            && self.writer.set_operating_limits(r.min_pct, r.max_pct)
        {
            self.recipe = i as u8 + 1;
        }
        self
    }

    /// Loads a recipe's limits, unless a manual zone's setpoint lies outside them: the writer
    /// would otherwise have to move a zone the operator holds. A recipe with a line speed starts
    /// a grade change on the line interlock.
    fn load_recipe(&mut self, value: f64) -> u32 {
        let index = value as usize;
        let Some(&RecipeLimits {
            min_pct: lo,
            max_pct: hi,
            line_speed_m_min,
            transport_traverses,
        }) = self
            .recipe_limits
            .get(index)
            .filter(|_| value.is_finite() && value >= 0.0 && value.fract() == 0.0 && index < 255)
        else {
            return Command::REFUSED_VALUE;
        };
        if self.manual.iter().flatten().any(|&v| v < lo || v > hi) {
            return Command::REFUSED_CONSTRAINT;
        }
        if !self.writer.set_operating_limits(lo, hi) {
            return Command::REFUSED_VALUE;
        }
        self.recipe = index as u8 + 1;
        if let (Some(line), Some(v)) = (&mut self.line, line_speed_m_min) {
            line.begin_grade(v, transport_traverses);
        }
        0
    }

    /// Holds every auto zone unless the line runs (`[line_signals]`, docs/operations.md).
    pub fn with_line_interlock(mut self, line: LineInterlock) -> Self {
        self.line = Some(line);
        self
    }

    /// An `actuator-fault` excludes its zone from control: the zone state becomes `excluded`,
    /// the controller holds it at its last good value (bumpless), until an operator's `auto`
    /// request for the zone returns it.
    pub fn exclude_on_fault(mut self, fdd: Sub<FddStatus>) -> Self {
        self.fdd_in = Some(fdd);
        self
    }

    /// Takes a new evaluation of the fault monitor: the bolt it names, if in auto, is excluded.
    fn take_fault(&mut self, cycle: u64) {
        let Some(sub) = &self.fdd_in else {
            return;
        };
        if sub.latest(&mut self.fdd).unwrap_or(0) == 0
            || self.fdd.evaluations == self.last_evaluation
        {
            return;
        }
        self.last_evaluation = self.fdd.evaluations;
        let z = self.fdd.diagnosed_zone as usize;
        if self.fdd.diagnosis != FDD_BOLT || z >= self.zones || self.excluded[z] {
            return;
        }
        let r = self.writer.report();
        let facts = self.layout.facts(z, r.zone_available[z], ZoneMode::Auto);
        if self.manual[z].is_none() && ZoneState::derive(facts) == ZoneState::Auto {
            self.excluded[z] = true;
            tracing::warn!(
                zone = z + 1,
                cycle,
                held_pct = r.sent_pct[z],
                "actuator fault: zone excluded from control, held at its last sent setpoint"
            );
        }
    }

    /// Applies one operator command; returns 0 or a `Command::REFUSED_*` code.
    fn apply(&mut self, c: &Command) -> u32 {
        let zone_cmd = matches!(
            c.kind,
            Command::SET_MANUAL | Command::SET_AUTO | Command::SET_MANUAL_SETPOINT
        );
        let (a, b) = (c.zone_first as usize, c.zone_last as usize);
        if zone_cmd && (a > b || b >= self.zones) {
            return Command::REFUSED_ZONE_RANGE;
        }
        let refused = |z| ZoneState::accepts_request(self.layout.facts(z, true, ZoneMode::Auto));
        if zone_cmd && (a..=b).any(|z| refused(z).is_err()) {
            return Command::REFUSED_ZONE_STATE;
        }
        match c.kind {
            Command::SET_MANUAL => {
                // Bumpless: a zone taken to manual stays at what it was being sent.
                let sent = &self.writer.report().sent_pct;
                for (m, &s) in self.manual[a..=b].iter_mut().zip(&sent[a..=b]) {
                    if m.is_none() {
                        *m = Some(s);
                    }
                }
            }
            Command::SET_AUTO => {
                self.manual[a..=b].fill(None);
                // The operator returns a zone the fault monitor excluded.
                self.excluded[a..=b].fill(false);
            }
            Command::SET_MANUAL_SETPOINT => {
                if !self.writer.limits().contains(c.value) {
                    return Command::REFUSED_VALUE;
                }
                if self.manual[a..=b].iter().any(Option::is_none) {
                    return Command::REFUSED_NOT_MANUAL;
                }
                self.manual[a..=b].fill(Some(c.value));
            }
            Command::HOLD => self.operator_hold = true,
            Command::RESUME => self.operator_hold = false,
            Command::SET_CONTROLLER if ControllerKind::from_value(c.value).is_some() => {}
            Command::SET_CONTROLLER => return Command::REFUSED_VALUE,
            Command::LOAD_RECIPE => return self.load_recipe(c.value),
            _ => return Command::REFUSED_UNKNOWN,
        }
        0
    }

    /// Logs each zone's emergency when it comes and when the node resets it (rare events: the
    /// log line's cost does not touch a fault-free cycle).
    fn log_emergencies(&mut self, cycle: u64) {
        let r = self.writer.report();
        let map = self.writer.zone_map();
        for (z, (logged, code)) in self.emcy_logged.iter_mut().zip(&r.emcy_code).enumerate() {
            if *logged == code.0 {
                continue;
            }
            let node = map.node_of_zone(z).unwrap_or(0);
            if code.is_reset() {
                tracing::info!(
                    zone = z + 1,
                    node,
                    cycle,
                    error_code = %format_args!("{:#06x}", *logged),
                    "heater emergency reset by its node"
                );
            } else {
                tracing::warn!(
                    zone = z + 1,
                    node,
                    cycle,
                    error_code = %format_args!("{:#06x}", code.0),
                    error_register = %format_args!("{:#04x}", r.emcy_register[z]),
                    meaning = code.meaning(),
                    "heater emergency: zone unavailable, held"
                );
            }
            *logged = code.0;
        }
    }

    fn fill_status(&mut self, cycle: u64, control_lost: bool, holding: bool) {
        let r = self.writer.report();
        let m = &mut *self.msg;
        let n = self.zones;
        m.sent_pct[..n].copy_from_slice(&r.sent_pct);
        for z in 0..n {
            // −1 marks "no status heard yet": no NaN ever crosses shared memory.
            m.applied_pct[z] = r.applied_pct[z].unwrap_or(-1.0);
            let mode = if self.manual[z].is_some() {
                ZoneMode::Manual
            } else {
                ZoneMode::Auto
            };
            m.mode[z] = mode.code();
            m.manual_pct[z] = self.manual[z].unwrap_or(0.0);
            m.available[z] = r.zone_available[z] as u8;
            let mut facts = self.layout.facts(z, r.zone_available[z], mode);
            facts.excluded = self.excluded[z];
            m.state[z] = ZoneState::derive(facts).code();
            m.emcy_code[z] = r.emcy_code[z].0;
            m.emcy_register[z] = r.emcy_register[z];
            m.output_pct[z] = r.heater_output_pct[z].unwrap_or(-1.0);
            m.status_faults[z] = r.faults[z].0;
            let reading = HeaterReading {
                sent_pct: r.sent_pct[z],
                applied_pct: r.applied_pct[z],
                output_pct: r.heater_output_pct[z],
                stuck_bit: r.faults[z].0 & FaultBits::STUCK != 0,
                // A silent node's report is stale and an emergency has its own alarm.
                trusted: r.started && r.zone_available[z] && r.emcy_code[z].is_reset(),
            };
            m.device[z] = self
                .device
                .as_mut()
                .map_or(0, |d| d.step(cycle, z, &reading));
        }
        let c = &r.counters;
        m.frames_sent = c.frames_sent;
        m.frames_received = c.rx_frames;
        m.malformed_frames = c.rx_malformed;
        m.reconnects = c.reconnects;
        m.error_frames = c.error_frames;
        m.bus_offs = c.bus_offs;
        m.bus_state = r.bus_state.code();
        m.holding = holding as u8;
        m.recipe = self.recipe;
        let limits = self.writer.limits();
        (m.limit_min_pct, m.limit_max_pct) = (limits.min_pct, limits.max_pct);
        m.started = r.started as u8;
        let a = &r.alarms;
        let mut bits = 0;
        if control_lost {
            bits |= alarm::CONTROL_TASK_LOST.bit;
        }
        if a.node_silent.iter().any(|&s| s) {
            bits |= alarm::HEATER_NODE_SILENT.bit;
        }
        // A bus-off link is dropped on purpose: can-bus-off says so, not can-bus-error.
        let bus_off = r.bus_state == ControllerState::BusOff;
        if a.bus_error && !bus_off {
            bits |= alarm::CAN_BUS_ERROR.bit;
        }
        if matches!(
            r.bus_state,
            ControllerState::Passive | ControllerState::BusOff
        ) {
            bits |= alarm::CAN_BUS_OFF.bit;
        }
        if a.startup_incomplete || a.started_from_safe.iter().any(|&s| s) {
            bits |= alarm::WRITER_STARTUP_INCOMPLETE.bit;
        }
        if r.emcy_code.iter().any(|c| !c.is_reset()) {
            bits |= alarm::HEATER_EMCY.bit;
        }
        if a.bad_target.iter().any(|&s| s) {
            bits |= alarm::SETPOINT_REJECTED.bit;
        }
        if self.publish_watch.failing(cycle, self.out.failures()) {
            bits |= alarm::PUBLISH_FAILED.bit;
        }
        m.stamp = Stamp {
            cycle,
            alarms: bits,
            publish_errors: self.out.failures(),
        };
    }
}

impl Task for WriterTask {
    fn id(&self) -> TaskId {
        TaskId::BoltWriter
    }

    fn run(&mut self, cx: &CycleContext) {
        let first = *self.first_cycle.get_or_insert(cx.cycle);
        for c in cx.commands {
            let status = self.apply(c);
            self.msg.last_command_id = c.id;
            self.msg.last_command_cycle = cx.cycle;
            self.msg.last_command_status = status;
        }
        self.take_fault(cx.cycle);
        if self.input.refresh(&mut self.setpoints).unwrap_or(0) > 0 {
            self.last_control = Some(cx.cycle);
        }
        let since = self.last_control.unwrap_or(first);
        let control_lost = cx.cycle.saturating_sub(since) > self.control_timeout;
        // The control task is alive but its controller is not trusted: hold as if lost.
        let controller_failed = self.setpoints.stamp.alarms & alarm::CONTROLLER_FAILED.bit != 0;
        let line_holds = self
            .line
            .as_ref()
            .is_some_and(|l| l.state() != LineState::Running);
        let holding =
            self.operator_hold || cx.safe_state || control_lost || controller_failed || line_holds;
        let target = (!control_lost
            && !controller_failed
            && self.setpoints.initialised != 0
            && self.last_control.is_some())
        .then(|| &self.setpoints.target_pct[..self.zones]);
        self.bus.set_cycle(cx.cycle);
        self.writer
            .on_cycle(cx.cycle, target, &self.manual, holding, self.bus.as_mut());
        self.log_emergencies(cx.cycle);
        if let Some(l) = &mut self.line {
            l.update(cx.cycle, self.writer.report());
        }
        self.fill_status(cx.cycle, control_lost, holding);
        if let Some(l) = &self.line {
            self.msg.stamp.alarms |= l.fill(cx.cycle, self.writer.report(), &mut self.msg);
        }
        // Counted by the publisher; the next status carries the count.
        let _ = self.out.publish(&self.msg);
    }
}
