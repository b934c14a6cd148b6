//! The bolt-writer's line interlock (docs/operations.md): the line PLC's status messages, taken
//! from the writer's bus, and the completed traverses, through the line's state machine
//! (`core::line_state`). Only `running` lets the writer take the controller's targets; every
//! other state holds them, and the control task, reading the state in `WriterStatus`, neither
//! integrates nor posts a step until the loop closes again.
//!
//! The interlock sits in the writer, not the control task, because the writer is the last stage
//! before the heaters and runs even when the control task is lost or in a process of its own.

use filmcd_core::line_state::{EngageRule, LineSignals, LineState, LineStateMachine};

use crate::alarm;
use crate::can::writer::WriterReport;
use crate::ipc::Sub;
use crate::shm::{LaneProfile, WriterStatus};

/// Settings of the interlock (from `[line_signals]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineSettings {
    /// No fresh status message for longer than this: `line-signal-lost`.
    pub timeout_cycles: u64,
    pub engage: EngageRule,
}

pub struct LineInterlock {
    s: LineSettings,
    machine: LineStateMachine,
    profile_in: Sub<LaneProfile>,
    last_profiles: u64,
    first_cycle: Option<u64>,
    signals: Option<LineSignals>,
}

impl LineInterlock {
    pub fn new(s: LineSettings, profile_in: Sub<LaneProfile>) -> Self {
        Self {
            machine: LineStateMachine::new(s.engage),
            s,
            profile_in,
            last_profiles: 0,
            first_cycle: None,
            signals: None,
        }
    }

    pub fn state(&self) -> LineState {
        self.machine.state()
    }

    /// A grade change to `speed_m_min` (a recipe with its line speed was loaded): the loop
    /// opens and closes again once film made at that speed reaches the gauge
    /// (`transport_traverses` on) and the line runs steadily.
    pub fn begin_grade(&mut self, speed_m_min: f64, transport_traverses: u32) {
        let before = self.machine.state();
        let now = self.signals.and_then(|s| s.speed_m_min);
        self.machine
            .begin_grade(speed_m_min, transport_traverses, now);
        tracing::info!(
            from = before.name(),
            to = self.machine.state().name(),
            grade_speed_m_min = speed_m_min,
            transport_traverses,
            "line state: a grade change"
        );
    }

    /// After the writer's cycle (its bus drained): advances the state machine; the state holds
    /// for the next cycle's write.
    pub fn update(&mut self, cycle: u64, report: &WriterReport) {
        let first = *self.first_cycle.get_or_insert(cycle);
        let fresh = report
            .line_status_cycle
            .is_some_and(|c| cycle.saturating_sub(c) <= self.s.timeout_cycles);
        self.signals = report.line_status.filter(|_| fresh).map(|s| LineSignals {
            running: s.running,
            sheet_break: s.sheet_break,
            gauge_on_sheet: s.gauge_on_sheet,
            speed_m_min: s.speed_m_min,
        });
        let before = self.machine.state();
        // At start the PLC has one timeout to be heard before it counts as lost.
        let waiting = report.line_status_cycle.is_none()
            && cycle.saturating_sub(first) <= self.s.timeout_cycles;
        if !waiting {
            self.machine.on_cycle(self.signals.as_ref());
        }
        // Read where it lies in shared memory; only a new traverse matters here.
        if let Ok(Some(p)) = self.profile_in.latest_ref()
            && p.profiles > self.last_profiles
        {
            self.last_profiles = p.profiles;
            let speed = self.signals.and_then(|s| s.speed_m_min);
            self.machine.on_traverse(p.valid != 0, speed);
        }
        let after = self.machine.state();
        if after != before {
            // Rare: a log line's cost does not touch a steady cycle.
            tracing::info!(
                cycle,
                from = before.name(),
                to = after.name(),
                speed_m_min = self.signals.and_then(|s| s.speed_m_min),
                "line state"
            );
        }
    }

    /// The line's fields of the writer's status, and its alarm bit.
    pub fn fill(&self, cycle: u64, report: &WriterReport, m: &mut WriterStatus) -> u64 {
        let last = report.line_status;
        m.line_signals = 1;
        m.line_state = self.machine.state().code();
        m.line_bits = last.map_or(0, |s| {
            u8::from(s.running) | u8::from(s.sheet_break) << 1 | u8::from(s.gauge_on_sheet) << 2
        });
        m.line_engage_count = self.machine.counted().min(255) as u8;
        m.line_speed_m_min = last.and_then(|s| s.speed_m_min).unwrap_or(-1.0);
        m.line_draw = last.and_then(|s| s.draw).unwrap_or(-1.0);
        m.line_grade_speed_m_min = self.machine.grade_speed().unwrap_or(-1.0);
        m.line_signal_age_cycles = report
            .line_status_cycle
            .map_or(u64::MAX, |c| cycle.saturating_sub(c));
        m.line_transitions = self.machine.transitions();
        m.line_frames = report.counters.line_frames;
        m.line_malformed = report.counters.line_malformed;
        if self.machine.state() == LineState::SignalLost {
            alarm::LINE_SIGNAL_LOST.bit
        } else {
            0
        }
    }
}

/// Whether the control loop may be closed, as the writer's status says: with no line signals
/// configured the line counts as running.
pub fn loop_may_close(w: &WriterStatus) -> bool {
    w.line_signals == 0 || w.line_state == LineState::Running.code()
}
