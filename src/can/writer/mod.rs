//! The die-bolt writer: turns the controller's per-cycle targets into rate-limited setpoint
//! frames and tracks what the heater nodes report back.
//!
//! It is plain state driven by [`BoltWriter::on_cycle`]; time is the cycle number only (no
//! clock reads), so a replay of the same inputs gives the same frames. All buffers are made
//! in [`BoltWriter::new`]; a cycle does not allocate.
//!
//! The setpoints it sends are the u of thesis Ch. 4 (Eq. 4.2) after the actuator limits and
//! the per-move limit (the constraints the controller also respects, Ch. 5); the writer
//! enforces them again so that no upstream fault reaches the heaters.

use super::{CanBus, CanFrame};
use crate::config::writer::{
    BoltWriterConfig, BoltWriterConfigError, BoltWriterConfigRaw, SetpointLimits,
};
use filmcd_core::wire::can::{BusErrorFrame, ControllerState};
use filmcd_core::wire::diebolt::{
    DieBoltMessage, EmcyCode, EmcyTarget, Emergency, FaultBits, NmtCommand, NmtState, ZoneMap,
};
use filmcd_core::wire::line_plc::{LinePlc, LineStatus};

/// Alarms raised by the writer (current state, not latched).
#[derive(Debug, Clone, PartialEq)]
pub struct WriterAlarms {
    /// Per zone: its heater node has been silent past `heartbeat_timeout_cycles`.
    pub node_silent: Vec<bool>,
    /// Per zone: it had no status by the startup timeout and started from `safe_start_pct`.
    pub started_from_safe: Vec<bool>,
    /// Per zone: this cycle's target or manual value was NaN/infinite (last value kept).
    pub bad_target: Vec<bool>,
    /// The bus failed this cycle or is disconnected.
    pub bus_error: bool,
    /// Some zones had no status at the startup timeout.
    pub startup_incomplete: bool,
}

/// Monotonic counters since construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriterCounters {
    pub frames_sent: u64,
    pub rx_frames: u64,
    /// Die-bolt frames of this map that failed to decode (bad DLC, range, zone index).
    pub rx_malformed: u64,
    /// Frames of other nodes or protocols, ignored.
    pub rx_foreign: u64,
    pub bus_errors: u64,
    pub reconnects: u64,
    pub reconnect_failures: u64,
    pub bad_targets: u64,
    /// NMT Start commands sent to nodes that reported boot-up or pre-operational.
    pub nmt_starts_sent: u64,
    /// Emergency messages (CiA 301 EMCY) taken from the heater nodes, error resets included.
    pub emcy_received: u64,
    /// SocketCAN error frames received (the transport's error mask chooses which).
    pub error_frames: u64,
    /// Times the local controller went bus-off.
    pub bus_offs: u64,
    /// The line PLC's status messages taken, those refused, and those that repeated the last
    /// one's alive counter (a PLC program that stopped: not fresh).
    pub line_frames: u64,
    pub line_malformed: u64,
    pub line_repeated: u64,
}

/// What the writer did and knows after one cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct WriterReport {
    pub cycle: u64,
    /// False while waiting for status before the first write.
    pub started: bool,
    /// Whether setpoint frames went out this cycle.
    pub wrote: bool,
    /// The setpoints last sent (before the first write: the start values chosen so far).
    pub sent_pct: Vec<f64>,
    /// The applied setpoints the heaters last reported, per zone.
    pub applied_pct: Vec<Option<f64>>,
    pub heater_output_pct: Vec<Option<f64>>,
    pub faults: Vec<FaultBits>,
    /// Per zone, the error code of the emergency its node reported and has not reset (0: none).
    pub emcy_code: Vec<EmcyCode>,
    /// Per zone, the node's error register as its last emergency for the zone reported it.
    pub emcy_register: Vec<u8>,
    /// Zone's node heard within the timeout and in NMT Operational, and no emergency standing.
    pub zone_available: Vec<bool>,
    /// The local CAN controller's fault-confinement state, from the bus's error frames
    /// (error-active until one says otherwise).
    pub bus_state: ControllerState,
    pub alarms: WriterAlarms,
    pub counters: WriterCounters,
    /// The line PLC's last status message (with [`BoltWriter::with_line_plc`]), and the cycle
    /// of the last fresh one (its alive counter moved).
    pub line_status: Option<LineStatus>,
    pub line_status_cycle: Option<u64>,
}

/// The die-bolt writer state machine.
pub struct BoltWriter {
    cfg: BoltWriterConfig,
    map: ZoneMap,
    frames: Vec<CanFrame>,
    node_last_heard: Vec<Option<u64>>,
    node_state: Vec<Option<NmtState>>,
    /// Cycle of the last NMT Start sent to each node (retried every heartbeat timeout while
    /// the node stays out of Operational).
    nmt_start_sent: Vec<Option<u64>>,
    first_cycle: Option<u64>,
    first_write_cycle: Option<u64>,
    connected: bool,
    next_reconnect: u64,
    backoff: u32,
    /// The line PLC whose status messages this bus carries, if any.
    plc: Option<LinePlc>,
    /// Limits of targets and manual values (a recipe's), within `cfg.limits`.
    operating: SetpointLimits,
    report: WriterReport,
}

impl BoltWriterConfig {
    fn to_raw(&self) -> BoltWriterConfigRaw {
        BoltWriterConfigRaw {
            zones: self.zone_map.zones(),
            zones_per_node: self.zone_map.zones_per_node(),
            first_node_id: self.zone_map.first_node_id(),
            max_move_pct_per_write: self.max_move_pct_per_write,
            write_every_cycles: self.write_every_cycles,
            heartbeat_timeout_cycles: self.heartbeat_timeout_cycles,
            startup_timeout_cycles: self.startup_timeout_cycles,
            reconnect_backoff_min_cycles: self.reconnect_backoff_min_cycles,
            reconnect_backoff_max_cycles: self.reconnect_backoff_max_cycles,
            safe_start_pct: self.safe_start_pct,
            setpoint_min_pct: self.limits.min_pct,
            setpoint_max_pct: self.limits.max_pct,
        }
    }
}

impl BoltWriter {
    /// Builds the writer; re-checks the config since its fields are public.
    pub fn new(cfg: BoltWriterConfig) -> Result<Self, BoltWriterConfigError> {
        let cfg = cfg.to_raw().validate("")?;
        let map = cfg.zone_map;
        let n = map.zones();
        let nodes = map.node_count();
        let placeholder = CanFrame::new_standard(0, &[]).map_err(|e| BoltWriterConfigError {
            key: "zones".into(),
            reason: e.to_string(),
        })?;
        Ok(Self {
            frames: vec![placeholder; map.setpoint_frame_count()],
            node_last_heard: vec![None; nodes],
            node_state: vec![None; nodes],
            nmt_start_sent: vec![None; nodes],
            first_cycle: None,
            first_write_cycle: None,
            connected: true,
            next_reconnect: 0,
            backoff: cfg.reconnect_backoff_min_cycles,
            plc: None,
            operating: cfg.limits,
            report: WriterReport {
                cycle: 0,
                started: false,
                wrote: false,
                sent_pct: vec![cfg.safe_start_pct; n],
                applied_pct: vec![None; n],
                heater_output_pct: vec![None; n],
                faults: vec![FaultBits::default(); n],
                emcy_code: vec![EmcyCode::ERROR_RESET; n],
                emcy_register: vec![0; n],
                zone_available: vec![false; n],
                bus_state: ControllerState::Active,
                alarms: WriterAlarms {
                    node_silent: vec![false; n],
                    started_from_safe: vec![false; n],
                    bad_target: vec![false; n],
                    bus_error: false,
                    startup_incomplete: false,
                },
                counters: WriterCounters::default(),
                line_status: None,
                line_status_cycle: None,
            },
            map,
            cfg,
        })
    }

    /// Takes the line PLC's status messages from the same bus (`[line_signals] source = "can"`).
    pub fn with_line_plc(mut self, plc: LinePlc) -> Self {
        self.plc = Some(plc);
        self
    }

    pub fn zone_map(&self) -> &ZoneMap {
        &self.map
    }

    /// The operating setpoint limits: the recipe's where one is loaded, else the hard ones.
    pub fn limits(&self) -> SetpointLimits {
        self.operating
    }

    /// The hard setpoint limits: nothing outside them is ever sent.
    pub fn hard_limits(&self) -> SetpointLimits {
        self.cfg.limits
    }

    /// Narrows (or widens back) the limits targets and manual values are held to, within the
    /// hard limits; `false` (nothing changed) otherwise. A zone outside the new limits moves
    /// in by the move limit per write, never in a jump.
    pub fn set_operating_limits(&mut self, min_pct: f64, max_pct: f64) -> bool {
        let l = SetpointLimits { min_pct, max_pct };
        let ok = min_pct.is_finite() && max_pct.is_finite() && min_pct < max_pct;
        if ok && self.cfg.limits.contains_range(&l) {
            self.operating = l;
            true
        } else {
            false
        }
    }

    pub fn report(&self) -> &WriterReport {
        &self.report
    }

    /// One controller cycle. `target_pct` is the controller's setpoint per zone (`None`: no
    /// new target, hold), `manual[z] = Some(v)` puts zone z at the operator's value, `hold`
    /// freezes every zone at its last sent value. Targets of the wrong length are treated as
    /// bad for every zone.
    pub fn on_cycle(
        &mut self,
        cycle: u64,
        target_pct: Option<&[f64]>,
        manual: &[Option<f64>],
        hold: bool,
        bus: &mut dyn CanBus,
    ) -> &WriterReport {
        let first = *self.first_cycle.get_or_insert(cycle);
        self.report.cycle = cycle;
        self.report.wrote = false;
        self.report.alarms.bus_error = !self.connected;
        self.report.alarms.bad_target.fill(false);

        if self.connected && !bus.is_connected() {
            self.on_bus_error(cycle);
        }
        if !self.connected && cycle >= self.next_reconnect {
            self.try_reconnect(cycle, bus);
        }
        if self.connected {
            self.drain_rx(cycle, bus);
            self.start_nodes(cycle, bus);
        }
        self.update_availability(cycle, first);

        if !self.report.started {
            // Start-up lasts until every zone has reported and is available: a node that boots
            // pre-operational is started first (NMT), so its zones are not unavailable the
            // moment start-up ends and no longer suppresses their alarm.
            let r = &self.report;
            let all_ready =
                r.applied_pct.iter().all(Option::is_some) && r.zone_available.iter().all(|&a| a);
            let timed_out =
                cycle.saturating_sub(first) >= u64::from(self.cfg.startup_timeout_cycles);
            if !(all_ready || timed_out) {
                return &self.report;
            }
            self.start_bumpless();
        }
        let write_due = match self.first_write_cycle {
            None => true,
            Some(c) => (cycle.saturating_sub(c)) % u64::from(self.cfg.write_every_cycles) == 0,
        };
        if write_due {
            self.first_write_cycle.get_or_insert(cycle);
            self.step_setpoints(target_pct, manual, hold);
            if self.connected {
                self.send_setpoints(cycle, bus);
            }
        }
        &self.report
    }

    /// Leaves startup: zones start from what their heaters applied, or the safe value.
    fn start_bumpless(&mut self) {
        let r = &mut self.report;
        r.started = true;
        for z in 0..r.sent_pct.len() {
            match r.applied_pct[z] {
                Some(a) => r.sent_pct[z] = a,
                None => {
                    r.sent_pct[z] = self.cfg.safe_start_pct;
                    r.alarms.started_from_safe[z] = true;
                }
            }
        }
        r.alarms.startup_incomplete = r.alarms.started_from_safe.iter().any(|&b| b);
    }

    /// Moves each zone's setpoint toward its target by at most the per-write limit; a zone that
    /// is not available keeps its last sent value (unless the operator set it by hand).
    fn step_setpoints(&mut self, target_pct: Option<&[f64]>, manual: &[Option<f64>], hold: bool) {
        let n = self.report.sent_pct.len();
        let max_move = self.cfg.max_move_pct_per_write;
        let r = &mut self.report;
        for z in 0..n {
            let last = r.sent_pct[z];
            let wanted = match manual.get(z).copied().flatten() {
                Some(v) => Some(v),
                // A zone whose node is silent, not operational or in emergency is held here
                // whatever the controller asks: the writer is the last stage before the bus.
                None if hold || !r.zone_available[z] => None,
                None => match target_pct {
                    Some(t) if t.len() == n => Some(t[z]),
                    Some(_) => Some(f64::NAN),
                    None => None,
                },
            };
            let Some(v) = wanted else { continue };
            if !v.is_finite() {
                r.alarms.bad_target[z] = true;
                r.counters.bad_targets += 1;
                continue;
            }
            let goal = v.clamp(self.operating.min_pct, self.operating.max_pct);
            let next = last + (goal - last).clamp(-max_move, max_move);
            // Rounding cannot leave the limits from in-range operands, clamp anyway: the
            // encoder rejects anything outside 0–100 and a rejected write is a lost write.
            r.sent_pct[z] = next.clamp(self.cfg.limits.min_pct, self.cfg.limits.max_pct);
        }
    }

    fn send_setpoints(&mut self, cycle: u64, bus: &mut dyn CanBus) {
        let count = match self
            .map
            .encode_setpoints(&self.report.sent_pct, &mut self.frames)
        {
            Ok(k) => k,
            // Unreachable with the clamps above; never send a partial set if it happens.
            Err(_) => return,
        };
        for frame in &self.frames[..count] {
            match bus.send(frame) {
                Ok(()) => self.report.counters.frames_sent += 1,
                Err(_) => {
                    self.report.counters.bus_errors += 1;
                    self.report.alarms.bus_error = true;
                    if !bus.is_connected() {
                        self.on_bus_error(cycle);
                    }
                    return;
                }
            }
        }
        self.report.wrote = true;
    }

    fn drain_rx(&mut self, cycle: u64, bus: &mut dyn CanBus) {
        // Bounded so a flooding peer cannot stall the cycle: several traverses' worth.
        let limit = 64 + 8 * (self.map.zones() + self.map.node_count());
        for _ in 0..limit {
            match bus.try_recv() {
                Ok(Some(frame)) => {
                    self.on_frame(cycle, &frame);
                    if !self.connected {
                        return; // bus-off: the link is dropped and reopened with backoff
                    }
                }
                Ok(None) => return,
                Err(_) => {
                    self.report.counters.bus_errors += 1;
                    self.report.alarms.bus_error = true;
                    if !bus.is_connected() {
                        self.on_bus_error(cycle);
                    }
                    return;
                }
            }
        }
    }

    fn on_frame(&mut self, cycle: u64, frame: &CanFrame) {
        if let Some(e) = BusErrorFrame::decode(frame) {
            self.report.counters.error_frames += 1;
            if let Some(state) = e.state() {
                self.on_controller_state(cycle, state);
            }
            return;
        }
        // Traffic proves the controller takes part in the bus again (a bus-off one hears
        // nothing), and that the link works: the next failure starts its backoff afresh.
        if self.report.bus_state == ControllerState::BusOff {
            self.report.bus_state = ControllerState::Active;
        }
        self.backoff = self.cfg.reconnect_backoff_min_cycles;
        let c = &mut self.report.counters;
        c.rx_frames += 1;
        if let Some(plc) = self.plc
            && plc.is_status(frame)
        {
            self.on_line_status(cycle, plc, frame);
            return;
        }
        let first_node = self.map.first_node_id();
        match self.map.decode(frame) {
            Ok(DieBoltMessage::Status(s)) => {
                self.report.applied_pct[s.zone] = Some(s.applied_pct);
                self.report.heater_output_pct[s.zone] = Some(s.output_pct);
                self.report.faults[s.zone] = s.faults;
                if let Some(node) = self.map.node_of_zone(s.zone) {
                    self.node_last_heard[usize::from(node - first_node)] = Some(cycle);
                }
            }
            Ok(DieBoltMessage::Heartbeat { node, state }) => {
                let k = usize::from(node - first_node);
                self.node_last_heard[k] = Some(cycle);
                self.node_state[k] = Some(state);
                if state == NmtState::BootUp {
                    // A node that (re)booted is started at once, whenever it was last started;
                    // its errors went with the reset (it reports those still present anew).
                    self.nmt_start_sent[k] = None;
                    let zones = self.map.zones_of_node(node);
                    self.report.emcy_code[zones.clone()].fill(EmcyCode::ERROR_RESET);
                    self.report.emcy_register[zones].fill(0);
                }
            }
            Ok(DieBoltMessage::Emergency(e)) => {
                c.emcy_received += 1;
                self.on_emergency(&e);
            }
            // Another master's setpoints: not ours to act on.
            Ok(DieBoltMessage::Setpoints { .. }) => c.rx_foreign += 1,
            Err(filmcd_core::wire::diebolt::DecodeError::Foreign(_)) => c.rx_foreign += 1,
            Err(_) => c.rx_malformed += 1,
        }
    }

    /// A status message is fresh when its alive counter moved: a PLC whose program stopped may
    /// go on sending its last frame from the CAN stack.
    fn on_line_status(&mut self, cycle: u64, plc: LinePlc, frame: &CanFrame) {
        let r = &mut self.report;
        match plc.decode(frame) {
            Ok(s) => {
                r.counters.line_frames += 1;
                if r.line_status.is_some_and(|last| last.counter == s.counter) {
                    r.counters.line_repeated += 1;
                } else {
                    r.line_status_cycle = Some(cycle);
                }
                r.line_status = Some(s);
            }
            Err(_) => r.counters.line_malformed += 1,
        }
    }

    /// An emergency stands for its zone (or every zone of its node) until the node resets it
    /// (error code 0) or reboots; the zones are unavailable meanwhile, so they are held.
    fn on_emergency(&mut self, e: &Emergency) {
        let zones = match e.target {
            EmcyTarget::Zone(z) => z..z + 1,
            EmcyTarget::Node => self.map.zones_of_node(e.node),
        };
        let r = &mut self.report;
        r.emcy_code[zones.clone()].fill(e.code);
        let register = if e.code.is_reset() { 0 } else { e.register };
        r.emcy_register[zones].fill(register);
    }

    /// The NMT master's part: a node that reports boot-up or pre-operational processes no
    /// setpoints (CiA 301), so it is sent Start, again every heartbeat timeout until its
    /// heartbeat says Operational. A stopped node was stopped on purpose and is left alone.
    fn start_nodes(&mut self, cycle: u64, bus: &mut dyn CanBus) {
        let retry = u64::from(self.cfg.heartbeat_timeout_cycles).max(1);
        for (k, node) in self.map.node_ids().enumerate() {
            let wants_start = matches!(
                self.node_state[k],
                Some(NmtState::BootUp | NmtState::PreOperational)
            );
            let due = self.nmt_start_sent[k].is_none_or(|c| cycle.saturating_sub(c) >= retry);
            if !(wants_start && due) {
                continue;
            }
            let Ok(frame) = self.map.encode_nmt(NmtCommand::Start, node) else {
                continue;
            };
            match bus.send(&frame) {
                Ok(()) => {
                    self.nmt_start_sent[k] = Some(cycle);
                    self.report.counters.nmt_starts_sent += 1;
                }
                Err(_) => {
                    self.report.counters.bus_errors += 1;
                    self.report.alarms.bus_error = true;
                    if !bus.is_connected() {
                        self.on_bus_error(cycle);
                    }
                    return;
                }
            }
        }
    }

    fn update_availability(&mut self, cycle: u64, first: u64) {
        let timeout = u64::from(self.cfg.heartbeat_timeout_cycles);
        let first_node = self.map.first_node_id();
        let r = &mut self.report;
        for z in 0..r.zone_available.len() {
            let Some(node) = self.map.node_of_zone(z) else {
                continue;
            };
            let k = usize::from(node - first_node);
            let silent = match self.node_last_heard[k] {
                Some(c) => cycle.saturating_sub(c) > timeout,
                None => cycle.saturating_sub(first) > timeout,
            };
            let heard = self.node_last_heard[k].is_some() && !silent;
            // CiA 301: PDOs are only processed in Operational; status-only nodes (no
            // heartbeat yet) count as operational since they are sending TPDOs.
            let operational = matches!(self.node_state[k], None | Some(NmtState::Operational));
            r.alarms.node_silent[z] = silent;
            r.zone_available[z] = heard && operational && r.emcy_code[z].is_reset();
        }
    }

    fn on_bus_error(&mut self, cycle: u64) {
        if self.connected {
            // The backoff is where the last failures left it: back to its minimum only once
            // a frame has arrived, so a link that fails each time it is reopened backs off.
            self.connected = false;
            self.next_reconnect = cycle + u64::from(self.backoff);
        }
        self.report.alarms.bus_error = true;
    }

    /// A bus-off controller takes no part in the bus: nothing it sends arrives. The link is
    /// dropped and reopened after the backoff, which doubles with every bus-off until frames
    /// arrive again. Error-passive and error-warning are reported, the link kept.
    fn on_controller_state(&mut self, cycle: u64, state: ControllerState) {
        let was = self.report.bus_state;
        self.report.bus_state = state;
        // Bus-off anew, or again on a link reopened while the controller had not recovered.
        if state == ControllerState::BusOff && (was != ControllerState::BusOff || self.connected) {
            self.report.counters.bus_offs += 1;
            if self.connected {
                self.connected = false;
                self.next_reconnect = cycle + u64::from(self.backoff);
                self.backoff = self
                    .backoff
                    .saturating_mul(2)
                    .min(self.cfg.reconnect_backoff_max_cycles);
            }
        }
    }

    /// Exponential backoff in cycles between `reconnect_backoff_min/max_cycles`.
    fn try_reconnect(&mut self, cycle: u64, bus: &mut dyn CanBus) {
        match bus.reconnect() {
            Ok(()) => {
                self.connected = true;
                self.report.counters.reconnects += 1;
                self.report.alarms.bus_error = false;
            }
            Err(_) => {
                self.report.counters.reconnect_failures += 1;
                self.backoff = self
                    .backoff
                    .saturating_mul(2)
                    .min(self.cfg.reconnect_backoff_max_cycles);
                self.next_reconnect = cycle + u64::from(self.backoff);
                self.report.alarms.bus_error = true;
            }
        }
    }
}

#[cfg(test)]
mod tests;
