//! The socket's alarm log: the shared alarm model ([`crate::alarm`]) fed, at every poll, from the
//! latest payloads. This file only derives the model's inputs (conditions and plant context)
//! from a [`Snapshot`]; what the states mean lives in the model.

use filmcd_core::fdd::device::{READBACK, SATURATED};
use filmcd_core::line_state::LineState;
use filmcd_core::zone::{ZoneFacts, ZoneMode, ZoneState};

use super::backend::Snapshot;
use crate::alarm::{self, AlarmModel, At, Context, Inputs, Transition};
use crate::shm::{FDD_BOLT, ZONE_MANUAL};

pub struct AlarmLog {
    pub model: AlarmModel,
    zone_bits: Vec<u64>,
    zone_states: Vec<ZoneState>,
    /// Start-up events (`alarm::START_EVENTS`) standing until acknowledged.
    events: u64,
    /// Conditions of the services around the cycle (`historian-lagging`,
    /// `sparkplug-disconnected`), as last reported.
    external: u64,
    /// `fdd.settle_traverses`: the fault alarms wait this many traverses after the loop closes.
    settle_traverses: u64,
    /// The traverse count when the loop last closed; `None` while it is open.
    closed_at: Option<u64>,
}

impl AlarmLog {
    pub fn new(zones: usize) -> Self {
        Self {
            model: AlarmModel::new(alarm::ALL, zones as u32),
            zone_bits: vec![0; zones],
            zone_states: vec![ZoneState::Auto; zones],
            events: 0,
            external: 0,
            settle_traverses: 0,
            closed_at: None,
        }
    }

    /// The fault alarms are suppressed for `n` traverses after the loop closes (0: never).
    pub fn set_settle_traverses(&mut self, n: u64) {
        self.settle_traverses = n;
    }

    /// The conditions the services around the cycle report (bits of
    /// `alarm::SERVICE_CONDITIONS`; others are ignored), taken at the next [`AlarmLog::observe`].
    pub fn set_external(&mut self, bits: u64) {
        self.external = bits & alarm::SERVICE_CONDITIONS;
    }

    /// Raises start-up events (bits of `alarm::START_EVENTS`; others are ignored).
    pub fn raise_events(&mut self, bits: u64) {
        self.events |= bits & alarm::START_EVENTS;
    }

    /// An operator acknowledged `bit`: a start-up event ends there.
    pub fn acknowledged(&mut self, bit: u64) {
        self.events &= !bit;
    }

    /// One step of the model on the snapshot seen at UTC `utc_ms`.
    pub fn observe(&mut self, s: &Snapshot, utc_ms: u64, on: impl FnMut(&Transition)) {
        let bits = s.alarm_bits() | self.events | self.external;
        self.zone_bits.fill(0);
        self.zone_states.fill(ZoneState::Auto);
        if let Some(w) = s.writer.as_deref() {
            let n = (w.zones as usize).min(self.zone_bits.len());
            // With the bus down (or the controller bus-off) every node is silent; can-bus-error
            // (can-bus-off) says so once, not per zone.
            let bus_off = w.bus_state == filmcd_core::wire::can::ControllerState::BusOff.code();
            let bus_up = bits & alarm::CAN_BUS_ERROR.bit == 0 && !bus_off;
            for z in 0..n {
                let available = w.available[z] == 1;
                // A zone its heater's emergency holds says so as heater-emcy, with the code,
                // not again as zone-unavailable.
                if w.emcy_code[z] != 0 {
                    self.zone_bits[z] = alarm::HEATER_EMCY.bit;
                } else if bus_up && !available {
                    self.zone_bits[z] = alarm::ZONE_UNAVAILABLE.bit;
                } else {
                    // The writer judges only zones it can trust the report of.
                    let d = w.device[z];
                    if d & READBACK != 0 {
                        self.zone_bits[z] |= alarm::ACTUATOR_READBACK.bit;
                    }
                    if d & SATURATED != 0 {
                        self.zone_bits[z] |= alarm::ACTUATOR_SATURATED.bit;
                    }
                }
                let mode = if w.mode[z] == ZONE_MANUAL {
                    ZoneMode::Manual
                } else {
                    ZoneMode::Auto
                };
                // Configuration (edge, disabled) from the writer's state; without exclusion, so a
                // zone the monitor excluded keeps its fault alarm in view.
                let state = ZoneState::from_code(w.state[z]);
                self.zone_states[z] = ZoneState::derive(ZoneFacts {
                    available,
                    mode,
                    edge: state == Some(ZoneState::Edge),
                    disabled: state == Some(ZoneState::Disabled),
                    ..ZoneFacts::default()
                });
            }
        }
        if let Some(f) = s.fdd.as_deref()
            && f.diagnosis == FDD_BOLT
            && let Some(b) = self.zone_bits.get_mut(f.diagnosed_zone as usize)
        {
            *b |= alarm::ACTUATOR_FAULT.bit;
        }
        let start_up = s.writer.as_ref().is_none_or(|w| w.started == 0)
            || s.setpoints.as_ref().is_some_and(|p| p.initialised == 0);
        // With the line PLC's signals the line's state says it; without them the gauge stops
        // sending samples when the line stops, which is what gauge-stale reports.
        let line = s
            .writer
            .as_deref()
            .filter(|w| w.line_signals != 0)
            .map(|w| LineState::from_code(w.line_state));
        let (line_stopped, gauge_off_sheet) = match line {
            Some(state) => (
                state != Some(LineState::Running),
                state.is_some_and(LineState::gauge_off_sheet),
            ),
            None => (bits & alarm::GAUGE_STALE.bit != 0, false),
        };
        let traverses = s.profile.as_ref().map_or(0, |p| p.profiles);
        let open_loop = !self.zone_states.contains(&ZoneState::Auto);
        // The loop closes when it leaves start-up, open loop and a line stop behind; the
        // traverse count restarts with the runtime (a gauge reboot keeps the lane map's count).
        self.closed_at = if start_up || open_loop || line_stopped {
            None
        } else {
            self.closed_at
                .filter(|&t| t <= traverses)
                .or(Some(traverses))
        };
        let settling = self
            .closed_at
            .is_none_or(|t| traverses < t + self.settle_traverses);
        let inputs = Inputs {
            at: At {
                cycle: s.cycle(),
                utc_ms,
            },
            traverses,
            bits,
            zone_bits: &self.zone_bits,
            context: Context {
                line_stopped,
                gauge_off_sheet,
                start_up,
                open_loop,
                settling,
                zone_states: &self.zone_states,
            },
        };
        self.model.update(&inputs, on);
    }

    /// Names of the alarms awaiting an acknowledgement, each once.
    pub fn unacknowledged_names(&self) -> Vec<&'static str> {
        let mut v: Vec<&'static str> = self.model.unacknowledged().map(|i| i.def.name).collect();
        v.dedup();
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::alarm::{Cause, State};
    use crate::shm::WriterStatus;

    fn snap(cycle: u64) -> Snapshot {
        let mut w: Box<WriterStatus> = Box::default();
        w.zones = 4;
        w.started = 1;
        w.stamp.cycle = cycle;
        w.available[..4].fill(1);
        Snapshot {
            writer: Some(w),
            ..Snapshot::default()
        }
    }

    #[test]
    fn unavailable_zone_raises_its_own_instance_unless_the_bus_is_down() {
        let mut log = AlarmLog::new(4);
        let mut seen = Vec::new();
        for c in 1..=4 {
            let mut s = snap(c);
            s.writer.as_mut().unwrap().available[2] = 0;
            log.observe(&s, c * 100, |t| seen.push((t.zone, t.to, t.at)));
        }
        // On-delay of two cycles.
        assert_eq!(
            seen,
            [(
                Some(2),
                State::Unacknowledged,
                At {
                    cycle: 3,
                    utc_ms: 300
                }
            )]
        );
        let mut s = snap(5);
        let w = s.writer.as_mut().unwrap();
        w.available[..4].fill(0);
        w.stamp.alarms = alarm::CAN_BUS_ERROR.bit;
        seen.clear();
        log.observe(&s, 500, |t| seen.push((t.zone, t.to, t.at)));
        assert_eq!(seen[0].0, None, "can-bus-error, line-wide");
        assert_eq!(seen[1].1, State::ReturnedUnacknowledged, "zone 3 cleared");
        assert_eq!(seen.len(), 2);
    }

    #[test]
    fn a_parked_or_stopped_line_suppresses_gauge_stale_and_a_running_one_annunciates_it() {
        use filmcd_core::line_state::LineState;
        let mut seen = Vec::new();
        let stale = |state: LineState, c: u64| {
            let mut s = snap(c);
            let w = s.writer.as_mut().unwrap();
            w.line_signals = 1;
            w.line_state = state.code();
            w.stamp.alarms = alarm::GAUGE_STALE.bit;
            s
        };
        for state in [
            LineState::Stopped,
            LineState::GaugeParked,
            LineState::SheetBreak,
        ] {
            let mut log = AlarmLog::new(4);
            log.observe(&stale(state, 1), 100, |t| seen.push((t.def.name, t.to)));
            assert_eq!(seen, [("gauge-stale", State::Suppressed)], "{state:?}");
            seen.clear();
        }
        let mut log = AlarmLog::new(4);
        log.observe(&stale(LineState::Running, 1), 100, |t| {
            seen.push((t.def.name, t.to))
        });
        assert_eq!(seen, [("gauge-stale", State::Unacknowledged)]);
        // Without line signals a stale gauge is itself the sign of a stopped line: annunciated.
        seen.clear();
        let mut s = snap(1);
        s.writer.as_mut().unwrap().stamp.alarms = alarm::GAUGE_STALE.bit;
        AlarmLog::new(4).observe(&s, 100, |t| seen.push((t.def.name, t.to)));
        assert_eq!(seen, [("gauge-stale", State::Unacknowledged)]);
    }

    #[test]
    fn a_condition_overtaken_between_two_polls_still_reaches_the_log() {
        let mut log = AlarmLog::new(4);
        let mut seen = Vec::new();
        let mut s = snap(1);
        // The newest payloads are clear; one they overtook carried no-new-traverse.
        s.passing_alarms = alarm::NO_NEW_TRAVERSE.bit;
        log.observe(&s, 100, |t| seen.push((t.def.name, t.to)));
        s = snap(2);
        log.observe(&s, 200, |t| seen.push((t.def.name, t.to)));
        assert_eq!(
            seen,
            [
                ("no-new-traverse", State::Unacknowledged),
                ("no-new-traverse", State::ReturnedUnacknowledged)
            ]
        );
    }

    #[test]
    fn heater_emergency_raises_heater_emcy_in_its_zone_instead_of_zone_unavailable() {
        let mut log = AlarmLog::new(4);
        let mut seen = Vec::new();
        for c in 1..=4 {
            let mut s = snap(c);
            let w = s.writer.as_mut().unwrap();
            w.available[1] = 0;
            w.emcy_code[1] = 0x4200;
            w.stamp.alarms = alarm::HEATER_EMCY.bit;
            log.observe(&s, c * 100, |t| seen.push((t.def.name, t.zone, t.to)));
        }
        assert_eq!(seen, [("heater-emcy", Some(1), State::Unacknowledged)]);
        seen.clear();
        log.observe(&snap(5), 500, |t| seen.push((t.def.name, t.zone, t.to)));
        assert_eq!(
            seen,
            [("heater-emcy", Some(1), State::ReturnedUnacknowledged)]
        );
    }

    #[test]
    fn device_conditions_raise_readback_and_saturated_in_their_zones_unless_the_node_is_away() {
        use filmcd_core::fdd::device::{READBACK, SATURATED};
        let mut log = AlarmLog::new(4);
        let mut seen = Vec::new();
        let mut s = snap(1);
        s.setpoints = Some(Box::default());
        s.setpoints.as_mut().unwrap().initialised = 1;
        let w = s.writer.as_mut().unwrap();
        w.device[0] = READBACK;
        w.device[3] = READBACK | SATURATED;
        log.observe(&s, 100, |t| seen.push((t.def.name, t.zone, t.to)));
        seen.sort_by_key(|e| (e.1, e.0));
        assert_eq!(
            seen,
            [
                ("actuator-readback", Some(0), State::Unacknowledged),
                ("actuator-readback", Some(3), State::Unacknowledged),
                ("actuator-saturated", Some(3), State::Unacknowledged),
            ]
        );
        // The node of zone 4 goes silent: its stale report is not judged, zone-unavailable says
        // what is wrong.
        seen.clear();
        for c in 2..=4 {
            let w = s.writer.as_mut().unwrap();
            w.stamp.cycle = c;
            w.available[3] = 0;
            log.observe(&s, c * 100, |t| seen.push((t.def.name, t.zone, t.to)));
        }
        assert!(seen.contains(&("actuator-readback", Some(3), State::ReturnedUnacknowledged)));
        assert!(seen.contains(&("actuator-saturated", Some(3), State::ReturnedUnacknowledged)));
        assert!(seen.contains(&("zone-unavailable", Some(3), State::Unacknowledged)));
        assert!(
            !seen.iter().any(|e| e.1 == Some(0)),
            "zone 1 stands: {seen:?}"
        );
    }

    fn fdd_diagnosing(zone: u32, evaluations: u64) -> Box<crate::shm::FddStatus> {
        let mut f: Box<crate::shm::FddStatus> = Box::default();
        f.zones = 4;
        f.evaluations = evaluations;
        f.ready = 1;
        f.diagnosis = FDD_BOLT;
        f.diagnosed_zone = zone;
        f
    }

    #[test]
    fn actuator_fault_is_raised_in_the_diagnosed_zone_and_suppressed_while_it_is_manual() {
        let mut log = AlarmLog::new(4);
        let mut seen = Vec::new();
        let mut s = snap(1);
        s.setpoints = Some(Box::default());
        s.setpoints.as_mut().unwrap().initialised = 1;
        s.fdd = Some(fdd_diagnosing(2, 1));
        log.observe(&s, 100, |t| seen.push((t.def.name, t.zone, t.to)));
        assert_eq!(seen, [("actuator-fault", Some(2), State::Unacknowledged)]);
        // Zone 1 (0-based) in manual: its fault is recorded, not annunciated.
        let mut s = snap(2);
        s.setpoints = Some(Box::default());
        s.setpoints.as_mut().unwrap().initialised = 1;
        s.writer.as_mut().unwrap().mode[1] = ZONE_MANUAL;
        s.fdd = Some(fdd_diagnosing(1, 2));
        seen.clear();
        log.observe(&s, 200, |t| seen.push((t.def.name, t.zone, t.to)));
        assert!(
            seen.contains(&("actuator-fault", Some(1), State::Suppressed)),
            "{seen:?}"
        );
    }

    #[test]
    fn fault_alarms_wait_the_settle_traverses_after_the_loop_closes() {
        let mut log = AlarmLog::new(4);
        log.set_settle_traverses(3);
        let mut seen = Vec::new();
        let at = |log: &mut AlarmLog, cycle: u64, traverses: u64, manual: bool| {
            let mut s = snap(cycle);
            s.setpoints = Some(Box::default());
            s.setpoints.as_mut().unwrap().initialised = 1;
            let mut p: Box<crate::shm::LaneProfile> = Box::default();
            p.profiles = traverses;
            s.profile = Some(p);
            if manual {
                s.writer.as_mut().unwrap().mode[..4].fill(ZONE_MANUAL);
            }
            s.fdd = Some(fdd_diagnosing(2, cycle));
            let mut out = Vec::new();
            log.observe(&s, cycle * 100, |t| out.push((t.to, t.cause)));
            out
        };
        // The loop closes at traverse 10: recorded, not annunciated, until traverse 13.
        seen.push(at(&mut log, 1, 10, false));
        seen.push(at(&mut log, 2, 12, false));
        seen.push(at(&mut log, 3, 13, false));
        assert_eq!(
            seen,
            [
                vec![(State::Suppressed, Cause::Suppressed)],
                vec![],
                vec![(State::Unacknowledged, Cause::Unsuppressed)]
            ]
        );
        // Open loop (every zone manual), then closed again at 15: the count starts afresh.
        assert_eq!(
            at(&mut log, 4, 14, true),
            [(State::Suppressed, Cause::Suppressed)]
        );
        assert_eq!(at(&mut log, 5, 15, false), []);
        assert_eq!(at(&mut log, 6, 17, false), []);
        assert_eq!(
            at(&mut log, 7, 18, false),
            [(State::Unacknowledged, Cause::Unsuppressed)]
        );
    }

    #[test]
    fn historian_lagging_reported_from_outside_raises_and_clears_after_its_off_delay() {
        let mut log = AlarmLog::new(4);
        let mut seen = Vec::new();
        log.set_external(alarm::HISTORIAN_LAGGING.bit | alarm::GAUGE_STALE.bit);
        log.observe(&snap(1), 100, |t| seen.push((t.def.name, t.to)));
        assert_eq!(
            seen,
            [("historian-lagging", State::Unacknowledged)],
            "only the services' bits are taken from outside"
        );
        seen.clear();
        log.set_external(0);
        for c in 2..=100 {
            log.observe(&snap(c), c * 100, |t| seen.push((t.def.name, t.to)));
        }
        assert!(seen.is_empty(), "still within the off-delay");
        for c in 101..=103 {
            log.observe(&snap(c), c * 100, |t| seen.push((t.def.name, t.to)));
        }
        assert_eq!(seen, [("historian-lagging", State::ReturnedUnacknowledged)]);
    }

    #[test]
    fn start_up_records_profile_invalid_as_suppressed() {
        let mut log = AlarmLog::new(4);
        let mut s = snap(1);
        s.writer.as_mut().unwrap().started = 0;
        s.writer.as_mut().unwrap().stamp.alarms = alarm::PROFILE_INVALID.bit;
        log.observe(&s, 0, |_| {});
        let i = log.model.logged().next().unwrap();
        assert_eq!(
            (i.def.name, i.state),
            ("profile-invalid", State::Suppressed)
        );
        assert!(log.unacknowledged_names().is_empty());
    }
}
