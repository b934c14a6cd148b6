//! The alarm model, shared by every part of the product that shows or handles alarms (the
//! control socket today; fault detection per die bolt, a web HMI, OPC UA events and MQTT later).
//!
//! This module holds the definitions: per alarm a stable name, a bit (tasks raise line-wide
//! alarms as bits in their payload's [`crate::shm::Stamp`]; zoned alarms are raised per zone
//! with the same bit), a priority, an on-delay and an off-delay, and the plant states that
//! suppress it. [`model`] is the ISA-18.2 state machine over instances of these definitions.
//! Neither reads a clock nor does I/O: both sit low in the dependency order.

pub mod model;
#[cfg(test)]
mod tests;

pub use model::{AlarmError, AlarmModel, At, Cause, Context, Inputs, Instance, State, Transition};

/// How urgently an operator must act.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Priority {
    Low,
    Medium,
    High,
    Critical,
}

impl Priority {
    pub fn name(self) -> &'static str {
        match self {
            Priority::Low => "low",
            Priority::Medium => "medium",
            Priority::High => "high",
            Priority::Critical => "critical",
        }
    }
}

/// A debounce delay, counted by the model's inputs — never wall time, so an alarm's behaviour is
/// the same live and in a replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delay {
    Cycles(u64),
    Traverses(u64),
}

impl Delay {
    pub const NONE: Delay = Delay::Cycles(0);
}

/// Plant states in which a definition is suppressed (not annunciated, but recorded).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Suppress {
    /// The instance's zone is held off control: neither in
    /// [`filmcd_core::zone::ZoneState::Auto`] nor an edge zone, whose setpoint the configuration
    /// holds still (zoned alarms only).
    pub zone_held: bool,
    pub line_stopped: bool,
    /// Start-up or open loop: the writer or the controller has not taken its start values yet.
    pub start_up: bool,
    /// No zone is in auto (the operators run the line open loop).
    pub open_loop: bool,
    /// The line's signals say the gauge cannot measure (line stopped, sheet break, head
    /// parked; `[line_signals]` only — without them nothing sets it).
    pub gauge_off_sheet: bool,
    /// The closed-loop start transient: fewer than `fdd.settle_traverses` traverses since the
    /// loop last closed (from start-up, open loop or a line stop).
    pub settling: bool,
}

impl Suppress {
    pub const NEVER: Suppress = Suppress {
        zone_held: false,
        line_stopped: false,
        start_up: false,
        open_loop: false,
        gauge_off_sheet: false,
        settling: false,
    };
}

/// One alarm definition. `name` and `bit` are stable: operators, files and tests name them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Definition {
    pub bit: u64,
    pub name: &'static str,
    pub priority: Priority,
    pub on_delay: Delay,
    pub off_delay: Delay,
    /// Raised per zone: an instance is (name, zone).
    pub zoned: bool,
    pub suppress: Suppress,
}

const fn line(bit: u32, name: &'static str, priority: Priority) -> Definition {
    Definition {
        bit: 1 << bit,
        name,
        priority,
        on_delay: Delay::NONE,
        off_delay: Delay::NONE,
        zoned: false,
        suppress: Suppress::NEVER,
    }
}

use Priority::{Critical, High, Low, Medium};

pub const CONTROL_TASK_LOST: Definition = line(0, "control-task-lost", Critical);
/// No gauge sample within `gauge.stale_timeout_ms`. Suppressed when the line's signals say the
/// gauge cannot measure (a stopped line parks its head).
pub const GAUGE_STALE: Definition = Definition {
    suppress: Suppress {
        gauge_off_sheet: true,
        settling: false,
        ..Suppress::NEVER
    },
    ..line(1, "gauge-stale", High)
};
pub const CYCLE_OVERRUN_SAFE_STATE: Definition = line(2, "cycle-overrun-safe-state", Critical);
pub const CAN_BUS_ERROR: Definition = line(3, "can-bus-error", High);
pub const HEATER_NODE_SILENT: Definition = line(4, "heater-node-silent", High);
pub const SOLVER_FAILURE: Definition = line(5, "solver-failure", Medium);
/// Invalid traverses are expected while the line is stopped or starting (no film, edges not
/// found yet), so they are not annunciated then.
pub const PROFILE_INVALID: Definition = Definition {
    suppress: Suppress {
        zone_held: false,
        line_stopped: true,
        start_up: true,
        open_loop: false,
        gauge_off_sheet: false,
        settling: false,
    },
    ..line(6, "profile-invalid", Low)
};
pub const WRITER_STARTUP_INCOMPLETE: Definition = line(7, "writer-startup-incomplete", Medium);
pub const SETPOINT_REJECTED: Definition = line(8, "setpoint-rejected", Medium);
pub const LANE_MAP_INPUT_LOST: Definition = line(9, "lane-map-input-lost", High);
pub const GAUGE_MALFORMED_FRAMES: Definition = line(10, "gauge-malformed-frames", Low);
/// A zone's heater node does not answer (`WriterStatus.available`). Zoned, so an operator sees
/// which bolt; on-delay of two cycles so one missed status frame is not an alarm; not during
/// start-up (nodes report in one by one) or with the line stopped.
pub const ZONE_UNAVAILABLE: Definition = Definition {
    on_delay: Delay::Cycles(2),
    zoned: true,
    suppress: Suppress {
        zone_held: false,
        line_stopped: true,
        start_up: true,
        open_loop: false,
        gauge_off_sheet: false,
        settling: false,
    },
    ..line(11, "zone-unavailable", Medium)
};
/// The gauge's traverse counter restarted or jumped: the lane map drops its traverses until
/// the new sequence has run `gauge.traverse_resync_count` traverses (the controller holds).
pub const GAUGE_TRAVERSE_RESET: Definition = line(12, "gauge-traverse-reset", High);
/// Samples arrive but no traverse completes within `gauge.no_traverse_timeout_s` (the
/// controller gets nothing new).
pub const NO_NEW_TRAVERSE: Definition = Definition {
    suppress: Suppress {
        gauge_off_sheet: true,
        settling: false,
        ..Suppress::NEVER
    },
    ..line(13, "no-new-traverse", High)
};
/// The controller worker panicked or its thread ended: the writer holds the last good
/// setpoints until the restarted worker has made a good step.
pub const CONTROLLER_FAILED: Definition = line(14, "controller-failed", Critical);
/// The operator-state file was unusable at start (set aside); the runtime took the previous
/// copy. An event: it stands until acknowledged.
pub const STATE_RESTORED: Definition = line(15, "state-restored", Medium);
/// The operator-state file and its previous copy were unusable (set aside): every zone is held
/// at the heaters' applied setpoints and the controller is off until an operator resumes. An
/// event: it stands until acknowledged.
pub const STATE_LOST: Definition = line(16, "state-lost", High);
/// A task's publishes keep failing (`ipc::PublishWatch`: three within 100 cycles): its
/// readers see stale samples. The failures are counted in every payload's stamp.
pub const PUBLISH_FAILED: Definition = line(17, "publish-failed", High);

/// The historian drops rows (its queue is full: a slow disk) or cannot write its database: the
/// line runs on, its history has gaps. Off-delay of a hundred cycles so a slow disk that keeps
/// dropping now and then reads as one alarm.
pub const HISTORIAN_LAGGING: Definition = Definition {
    off_delay: Delay::Cycles(100),
    ..line(18, "historian-lagging", Low)
};

/// The fault monitor (thesis §6.4) names this zone's die bolt: its generator exceeds its
/// threshold by the largest ratio. Raised per evaluated traverse (the thresholds are set for the
/// configured false-alarm rate per test, so no on-delay); the off-delay keeps a stuck bolt,
/// which shows only while the loop asks it to move, one alarm. Suppressed while the zone is held
/// off control (manual: the residual then mostly sees the operator's moves; unavailable,
/// disabled, excluded: the zone's own alarm or the engineer says more), at start-up or line
/// stop, and while the loop settles (`fdd.settle_traverses`). An edge zone is judged: its
/// setpoint stands still, so a dead element there is seen.
pub const ACTUATOR_FAULT: Definition = Definition {
    off_delay: Delay::Traverses(5),
    zoned: true,
    suppress: Suppress {
        zone_held: true,
        line_stopped: true,
        start_up: true,
        open_loop: false,
        gauge_off_sheet: false,
        settling: true,
    },
    ..line(19, "actuator-fault", High)
};
/// The fault monitor names the gauge (a sensor fault, Eq. 6.31). Suppressed with the loop
/// open, at start-up, with the line stopped and while the loop settles.
pub const GAUGE_FAULT: Definition = Definition {
    off_delay: Delay::Traverses(5),
    suppress: Suppress {
        zone_held: false,
        line_stopped: true,
        start_up: true,
        open_loop: true,
        gauge_off_sheet: false,
        settling: true,
    },
    ..line(20, "gauge-fault", High)
};

/// A heater node reported an emergency (CiA 301 EMCY: over-temperature, open heater circuit,
/// …) for this zone, or for its whole node, and has not reset it: the zone is unavailable and
/// held until the error reset. Zoned; the `alarms` view carries the error code. Not
/// suppressed: a heater fault matters in every plant state.
pub const HEATER_EMCY: Definition = Definition {
    zoned: true,
    ..line(21, "heater-emcy", High)
};

/// The runtime's CAN controller is error-passive or bus-off (SocketCAN error frames): at
/// error-passive it still sends but the bus sees errors from it and a bus-off may follow; at
/// bus-off nothing it sends arrives, the writer drops the link and reopens it with backoff,
/// and the heaters keep their last setpoints. One alarm for both, the operator's response being
/// the same (the bus: wiring, termination, a failing node); the `alarms` view names the state
/// in `bus_state`. Off-delay of a hundred cycles so a bus flickering between error-active and
/// error-passive reads as one alarm.
pub const CAN_BUS_OFF: Definition = Definition {
    off_delay: Delay::Cycles(100),
    ..line(22, "can-bus-off", High)
};

/// The Sparkplug B publisher has not reached its MQTT broker for `sparkplug.disconnected_alarm_s`:
/// the plant's collection misses this line's traverses (dropped and counted), the line runs on.
pub const SPARKPLUG_DISCONNECTED: Definition = line(23, "sparkplug-disconnected", Low);

/// The line PLC's status message is missing or stale (`[line_signals]`): the line's state is
/// not known, so the writer holds and the loop stays open until the PLC is heard again and the
/// line has run its engage traverses (docs/operations.md).
pub const LINE_SIGNAL_LOST: Definition = line(24, "line-signal-lost", High);

/// The historian's PostgreSQL server has been unreachable for
/// `historian.postgres.unreachable_alarm_s`, or refuses the replicator (a newer schema, a
/// failed login): the rows wait in SQLite and are sent when it is back, the line runs on.
pub const HISTORIAN_SERVER_UNREACHABLE: Definition = line(25, "historian-server-unreachable", Low);

/// A heater does not follow what it was sent: its applied setpoint off the sent one, or its
/// output off its applied setpoint, past `writer.readback_deadband_pct` for longer than
/// `writer.readback_alarm_ms`, or its status reports "does not follow" (`fdd::device`; a stuck
/// bolt shows here as soon as the loop asks it to move). Zoned; not while the zone's node is
/// unavailable or in an emergency (those have their own alarms) and not at start-up.
pub const ACTUATOR_READBACK: Definition = Definition {
    zoned: true,
    suppress: Suppress {
        start_up: true,
        ..Suppress::NEVER
    },
    ..line(26, "actuator-readback", High)
};

/// A heater's output has stayed within `writer.saturation_band_pct` of 0 % or 100 % for longer
/// than `writer.saturated_alarm_ms`: the bolt has no authority left in one direction. Zoned; not
/// at start-up.
pub const ACTUATOR_SATURATED: Definition = Definition {
    zoned: true,
    suppress: Suppress {
        start_up: true,
        ..Suppress::NEVER
    },
    ..line(27, "actuator-saturated", Medium)
};

/// The controller's setpoints picket: a run of zones in auto alternating high, low, high
/// (`fdd::picketing`, `[fdd] picketing_*`), the pattern of a controller correcting what the
/// bolts cannot resolve (a misaligned zone map, a model narrower than the line's). Line-wide;
/// the `alarms` view names the zones and the amplitude. On- and off-delay of three traverses so
/// one step's pattern is not an alarm; not at start-up, with the loop open or the line stopped.
pub const PICKETING: Definition = Definition {
    on_delay: Delay::Traverses(3),
    off_delay: Delay::Traverses(3),
    suppress: Suppress {
        start_up: true,
        open_loop: true,
        line_stopped: true,
        ..Suppress::NEVER
    },
    ..line(28, "picketing", Medium)
};

/// The zone map's estimated shift against the bolts' true responses (`fdd::alignment`, from
/// the loop's own moves) is past `fdd.misalignment_lanes` and significant: the controllers act
/// on the wrong lanes (a drifted map, a changed neck-in). Line-wide; the `alarms` view gives
/// the shift and its standard error. Not at start-up, with the loop open, the line stopped or
/// while the loop settles.
pub const MAPPING_MISALIGNED: Definition = Definition {
    on_delay: Delay::Traverses(3),
    off_delay: Delay::Traverses(10),
    suppress: Suppress {
        start_up: true,
        open_loop: true,
        line_stopped: true,
        settling: true,
        ..Suppress::NEVER
    },
    ..line(29, "mapping-misaligned", Medium)
};

/// Conditions the services around the cycle report to the control socket (not bits of a
/// payload): the socket takes only these from them.
pub const SERVICE_CONDITIONS: u64 =
    HISTORIAN_LAGGING.bit | SPARKPLUG_DISCONNECTED.bit | HISTORIAN_SERVER_UNREACHABLE.bit;

/// Alarms the control socket raises itself, once, at start (events of the start-up, not
/// conditions of a payload); each stands until acknowledged.
pub const START_EVENTS: u64 = STATE_RESTORED.bit | STATE_LOST.bit;

/// Every alarm the runtime can raise, in bit order.
pub const ALL: &[Definition] = &[
    CONTROL_TASK_LOST,
    GAUGE_STALE,
    CYCLE_OVERRUN_SAFE_STATE,
    CAN_BUS_ERROR,
    HEATER_NODE_SILENT,
    SOLVER_FAILURE,
    PROFILE_INVALID,
    WRITER_STARTUP_INCOMPLETE,
    SETPOINT_REJECTED,
    LANE_MAP_INPUT_LOST,
    GAUGE_MALFORMED_FRAMES,
    ZONE_UNAVAILABLE,
    GAUGE_TRAVERSE_RESET,
    NO_NEW_TRAVERSE,
    CONTROLLER_FAILED,
    STATE_RESTORED,
    STATE_LOST,
    PUBLISH_FAILED,
    HISTORIAN_LAGGING,
    ACTUATOR_FAULT,
    GAUGE_FAULT,
    HEATER_EMCY,
    CAN_BUS_OFF,
    SPARKPLUG_DISCONNECTED,
    LINE_SIGNAL_LOST,
    HISTORIAN_SERVER_UNREACHABLE,
    ACTUATOR_READBACK,
    ACTUATOR_SATURATED,
    PICKETING,
    MAPPING_MISALIGNED,
];

/// Names of the alarms set in `bits`, in bit order, without allocating.
pub fn names(bits: u64) -> impl Iterator<Item = &'static str> {
    ALL.iter()
        .filter(move |a| bits & a.bit != 0)
        .map(|a| a.name)
}

pub fn by_name(name: &str) -> Option<Definition> {
    ALL.iter().copied().find(|a| a.name == name)
}
