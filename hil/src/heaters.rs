//! Heater-node emulation: one CANopen node per `zones_per_node` die-bolt zones.
//!
//! Each node takes setpoints from its RPDOs (only in NMT Operational, as CiA 301 has it),
//! moves its applied setpoint toward the command at its own rate limit, lags the heater
//! output behind the applied setpoint, and reports both in its status TPDO every status
//! period, plus a heartbeat with its NMT state. Faults are injected per zone (stuck: ignores
//! setpoints; fault bits; a heater fault, reported as a CiA 301 emergency when it comes and
//! with an error reset when it goes) and per node (silent: sends nothing).
//!
//! Driven by the plant's main loop: feed received frames to [`HeaterNodes::on_frame`], call
//! [`HeaterNodes::step`] with the elapsed time and transmit what it appends.

use filmcd_core::wire::can::CanFrame;
use filmcd_core::wire::diebolt::{
    DieBoltMessage, EmcyCode, EmcyTarget, Emergency, FaultBits, NmtState, ZoneMap, ZoneMapError,
    ZoneStatus, error_register,
};
use serde::Deserialize;
use thiserror::Error;

/// CANopen NMT command COB-ID (master → nodes), payload [command, node id or 0 = all].
pub const NMT_COMMAND_COB_ID: u32 = 0x000;

/// The heater nodes' part of the plant config's `[can]` (all of it but the hub's `listen`);
/// the zones are the line's. In the file, periods are wall seconds (what the runtime's timeouts
/// see); the plant scales them to process seconds before validating.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HeaterNodesConfigRaw {
    pub zones_per_node: usize,
    pub first_node_id: u8,
    pub heartbeat_period_s: f64,
    pub status_period_s: f64,
    /// How fast a heater's applied setpoint follows its command, % per second.
    pub rate_limit_pct_per_s: f64,
    /// Time constant of the heater output following the applied setpoint.
    pub output_tau_s: f64,
    pub initial_applied_pct: f64,
    /// Go to Operational by themselves after boot-up; otherwise (the default, as a CiA 301
    /// node without auto-start) stay pre-operational until an NMT master sends Start.
    pub boot_operational: bool,
}

impl Default for HeaterNodesConfigRaw {
    fn default() -> Self {
        Self {
            zones_per_node: 8,
            first_node_id: 1,
            heartbeat_period_s: 0.1,
            status_period_s: 0.05,
            rate_limit_pct_per_s: 2.0,
            output_tau_s: 5.0,
            initial_applied_pct: 50.0,
            boot_operational: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Error)]
#[error("{key}: {reason}")]
pub struct HeaterConfigError {
    pub key: String,
    pub reason: String,
}

/// Validated heater-node configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct HeaterNodesConfig {
    pub zone_map: ZoneMap,
    pub heartbeat_period_s: f64,
    pub status_period_s: f64,
    pub rate_limit_pct_per_s: f64,
    pub output_tau_s: f64,
    pub initial_applied_pct: f64,
    pub boot_operational: bool,
}

impl HeaterNodesConfigRaw {
    /// Validates for a line of `zones` zones; keys are named under `prefix`.
    pub fn validate(
        &self,
        zones: usize,
        prefix: &str,
    ) -> Result<HeaterNodesConfig, HeaterConfigError> {
        let err = |field: &str, reason: String| HeaterConfigError {
            key: format!("{prefix}.{field}"),
            reason,
        };
        // The zones are the line's: a map that does not fit is this section's zones_per_node.
        let zone_map =
            ZoneMap::new(zones, self.zones_per_node, self.first_node_id).map_err(|e| match e {
                ZoneMapError::FirstNodeId(_) => err("first_node_id", e.reason()),
                _ => err("zones_per_node", e.reason()),
            })?;
        for (field, v) in [
            ("heartbeat_period_s", self.heartbeat_period_s),
            ("status_period_s", self.status_period_s),
            ("rate_limit_pct_per_s", self.rate_limit_pct_per_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(err(field, format!("must be a positive number, got {v}")));
            }
        }
        if !(self.output_tau_s.is_finite() && self.output_tau_s >= 0.0) {
            let v = self.output_tau_s;
            return Err(err(
                "output_tau_s",
                format!("must be a number >= 0, got {v}"),
            ));
        }
        if !(0.0..=100.0).contains(&self.initial_applied_pct) {
            let v = self.initial_applied_pct;
            return Err(err(
                "initial_applied_pct",
                format!("must be in 0..=100, got {v}"),
            ));
        }
        Ok(HeaterNodesConfig {
            zone_map,
            heartbeat_period_s: self.heartbeat_period_s,
            status_period_s: self.status_period_s,
            rate_limit_pct_per_s: self.rate_limit_pct_per_s,
            output_tau_s: self.output_tau_s,
            initial_applied_pct: self.initial_applied_pct,
            boot_operational: self.boot_operational,
        })
    }
}

/// A heater fault a node detects and reports by emergency message (and in its status fault
/// bits). It is a report only: what the film sees of a failed element is the scenario's
/// `dead-element`, so the two can be combined or not.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeaterFault {
    OverTemperature,
    OpenCircuit,
}

impl HeaterFault {
    pub fn emcy_code(self) -> EmcyCode {
        match self {
            Self::OverTemperature => EmcyCode::OVER_TEMPERATURE,
            Self::OpenCircuit => EmcyCode::OPEN_HEATER_CIRCUIT,
        }
    }

    /// The error register's class bit of this fault (object 0x1001).
    fn register(self) -> u8 {
        match self {
            Self::OverTemperature => error_register::TEMPERATURE,
            Self::OpenCircuit => error_register::CURRENT,
        }
    }

    fn fault_bits(self) -> u8 {
        match self {
            Self::OverTemperature => FaultBits::OVER_TEMPERATURE,
            Self::OpenCircuit => FaultBits::OPEN_CIRCUIT,
        }
    }
}

/// Whether a periodic message is due; keeps the remainder so the period does not drift with
/// the step size (and a tolerance so 10 × 0.01 s counts as 0.1 s).
fn due(elapsed_s: &mut f64, period_s: f64) -> bool {
    if *elapsed_s + 1e-9 < period_s {
        return false;
    }
    *elapsed_s -= period_s;
    if *elapsed_s + 1e-9 >= period_s {
        *elapsed_s = 0.0; // a long step: send once, not a burst
    }
    true
}

struct Node {
    state: NmtState,
    silent: bool,
    booted: bool,
    since_heartbeat_s: f64,
    since_status_s: f64,
}

/// Counters of what the nodes received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HeaterCounters {
    pub setpoint_frames: u64,
    /// Setpoint frames dropped because the node was not Operational.
    pub ignored_not_operational: u64,
    pub nmt_commands: u64,
    pub malformed: u64,
    /// Emergency messages sent (error resets included).
    pub emcy_sent: u64,
}

/// All heater nodes of one line.
pub struct HeaterNodes {
    cfg: HeaterNodesConfig,
    nodes: Vec<Node>,
    commanded: Vec<f64>,
    applied: Vec<f64>,
    output: Vec<f64>,
    stuck: Vec<bool>,
    faults: Vec<FaultBits>,
    heater_faults: Vec<Option<HeaterFault>>,
    /// Emergency messages waiting for the next step: (node index, zone, fault or reset).
    emcy_pending: Vec<(usize, usize, Option<HeaterFault>)>,
    counters: HeaterCounters,
}

impl HeaterNodes {
    pub fn new(cfg: HeaterNodesConfig) -> Self {
        let n = cfg.zone_map.zones();
        let start = cfg.initial_applied_pct;
        Self {
            nodes: (0..cfg.zone_map.node_count())
                .map(|_| Node {
                    state: NmtState::BootUp,
                    silent: false,
                    booted: false,
                    since_heartbeat_s: 0.0,
                    since_status_s: 0.0,
                })
                .collect(),
            commanded: vec![start; n],
            applied: vec![start; n],
            output: vec![start; n],
            stuck: vec![false; n],
            faults: vec![FaultBits::default(); n],
            heater_faults: vec![None; n],
            emcy_pending: Vec::new(),
            counters: HeaterCounters::default(),
            cfg,
        }
    }

    pub fn zone_map(&self) -> &ZoneMap {
        &self.cfg.zone_map
    }

    pub fn applied_pct(&self) -> &[f64] {
        &self.applied
    }

    pub fn commanded_pct(&self) -> &[f64] {
        &self.commanded
    }

    pub fn output_pct(&self) -> &[f64] {
        &self.output
    }

    pub fn counters(&self) -> HeaterCounters {
        self.counters
    }

    pub fn nmt_state(&self, node: u8) -> Option<NmtState> {
        self.node_index(node).map(|k| self.nodes[k].state)
    }

    fn node_index(&self, node: u8) -> Option<usize> {
        let ids = self.cfg.zone_map.node_ids();
        ids.contains(&node).then(|| usize::from(node - ids.start))
    }

    /// A stuck heater keeps its applied setpoint whatever it is told (out-of-range zones are
    /// ignored).
    pub fn set_stuck(&mut self, zone: usize, stuck: bool) {
        if let Some(s) = self.stuck.get_mut(zone) {
            *s = stuck;
        }
    }

    /// A silent node transmits nothing (its heaters still act on setpoints).
    pub fn set_silent(&mut self, node: u8, silent: bool) {
        if let Some(k) = self.node_index(node) {
            self.nodes[k].silent = silent;
        }
    }

    /// Fault bits the zone reports in its status.
    pub fn set_fault_bits(&mut self, zone: usize, bits: FaultBits) {
        if let Some(f) = self.faults.get_mut(zone) {
            *f = bits;
        }
    }

    /// A heater fault comes (`Some`) or goes (`None`) on `zone`: the node reports it by an
    /// emergency message at its next step (an error reset when it goes), and in the zone's
    /// status fault bits while it stands. Out-of-range zones and no change are ignored.
    pub fn set_heater_fault(&mut self, zone: usize, fault: Option<HeaterFault>) {
        let Some(slot) = self.heater_faults.get_mut(zone) else {
            return;
        };
        if *slot == fault {
            return;
        }
        *slot = fault;
        let node = self.cfg.zone_map.node_of_zone(zone);
        if let Some(k) = node.and_then(|n| self.node_index(n)) {
            self.emcy_pending.push((k, zone, fault));
        }
    }

    pub fn heater_fault(&self, zone: usize) -> Option<HeaterFault> {
        self.heater_faults.get(zone).copied().flatten()
    }

    /// The node's error register: the class bits of its standing faults, and the generic bit
    /// with any (CiA 301: set whenever an error is present).
    fn error_register(&self, node_id: u8) -> u8 {
        let bits = self.cfg.zone_map.zones_of_node(node_id).fold(0, |acc, z| {
            acc | self.heater_faults[z].map_or(0, HeaterFault::register)
        });
        if bits == 0 {
            0
        } else {
            bits | error_register::GENERIC
        }
    }

    /// Appends the emergency frame for `zone` (its fault, or an error reset) to `out`.
    fn push_emcy(
        &mut self,
        node_id: u8,
        zone: usize,
        fault: Option<HeaterFault>,
        out: &mut Vec<CanFrame>,
    ) {
        let e = Emergency {
            node: node_id,
            code: fault.map_or(EmcyCode::ERROR_RESET, HeaterFault::emcy_code),
            register: self.error_register(node_id),
            target: EmcyTarget::Zone(zone),
        };
        if let Ok(f) = self.cfg.zone_map.encode_emcy(&e) {
            out.push(f);
            self.counters.emcy_sent += 1;
        }
    }

    /// Handles one received frame: RPDO setpoints and NMT commands; anything else is ignored.
    pub fn on_frame(&mut self, frame: &CanFrame) {
        if frame.id_word() == NMT_COMMAND_COB_ID {
            self.on_nmt(frame.data());
            return;
        }
        match self.cfg.zone_map.decode(frame) {
            Ok(DieBoltMessage::Setpoints {
                first_zone,
                count,
                pct,
            }) => {
                let node = self.cfg.zone_map.node_of_zone(first_zone);
                let k = node.and_then(|n| self.node_index(n));
                let Some(k) = k else { return };
                if self.nodes[k].state != NmtState::Operational {
                    self.counters.ignored_not_operational += 1;
                    return;
                }
                self.counters.setpoint_frames += 1;
                for (i, &v) in pct.iter().enumerate().take(count) {
                    self.commanded[first_zone + i] = v;
                }
            }
            Ok(_) | Err(filmcd_core::wire::diebolt::DecodeError::Foreign(_)) => {}
            Err(_) => self.counters.malformed += 1,
        }
    }

    fn on_nmt(&mut self, data: &[u8]) {
        let [command, target] = data else {
            self.counters.malformed += 1;
            return;
        };
        self.counters.nmt_commands += 1;
        let ids = self.cfg.zone_map.node_ids();
        for (k, node) in self.nodes.iter_mut().enumerate() {
            let id = ids.start + k as u8;
            if *target != 0 && *target != id {
                continue;
            }
            match command {
                0x01 => node.state = NmtState::Operational,
                0x02 => node.state = NmtState::Stopped,
                0x80 => node.state = NmtState::PreOperational,
                // Reset node / communication: boot again on the next step.
                0x81 | 0x82 => {
                    node.state = NmtState::BootUp;
                    node.booted = false;
                }
                _ => {}
            }
        }
    }

    /// Advances the heaters by `dt_s` seconds and appends the frames due to `out`.
    pub fn step(&mut self, dt_s: f64, out: &mut Vec<CanFrame>) {
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            0.0
        };
        let max_move = self.cfg.rate_limit_pct_per_s * dt;
        let lag = if self.cfg.output_tau_s > 0.0 {
            1.0 - (-dt / self.cfg.output_tau_s).exp()
        } else {
            1.0
        };
        for z in 0..self.applied.len() {
            if !self.stuck[z] {
                let d = (self.commanded[z] - self.applied[z]).clamp(-max_move, max_move);
                self.applied[z] = (self.applied[z] + d).clamp(0.0, 100.0);
            }
            self.output[z] =
                (self.output[z] + lag * (self.applied[z] - self.output[z])).clamp(0.0, 100.0);
        }
        let map = self.cfg.zone_map;
        for (k, node_id) in map.node_ids().enumerate() {
            let node = &mut self.nodes[k];
            if !node.booted {
                // CiA 301 boot-up message, then pre-operational until an NMT master starts
                // the node (or Operational at once when configured to start by itself).
                node.booted = true;
                node.state = if self.cfg.boot_operational {
                    NmtState::Operational
                } else {
                    NmtState::PreOperational
                };
                node.since_heartbeat_s = 0.0;
                node.since_status_s = self.cfg.status_period_s;
                if !node.silent {
                    out.extend(map.encode_heartbeat(node_id, NmtState::BootUp).ok());
                    // A reset cleared the node's error history: faults still present are
                    // reported anew (EMCY is allowed in pre-operational).
                    for z in map.zones_of_node(node_id) {
                        if let Some(f) = self.heater_faults[z] {
                            self.push_emcy(node_id, z, Some(f), out);
                        }
                    }
                }
                // Boot-up reported every standing fault: nothing older is still pending.
                self.emcy_pending.retain(|p| p.0 != k);
            }
            let node = &mut self.nodes[k];
            node.since_heartbeat_s += dt;
            node.since_status_s += dt;
            let heartbeat_due = due(&mut node.since_heartbeat_s, self.cfg.heartbeat_period_s);
            let status_due = due(&mut node.since_status_s, self.cfg.status_period_s)
                && node.state == NmtState::Operational;
            if node.silent {
                // What a silent node would have said is lost, as on a bus it cannot reach.
                self.emcy_pending.retain(|p| p.0 != k);
                continue;
            }
            let mut i = 0;
            while i < self.emcy_pending.len() {
                let (pk, zone, fault) = self.emcy_pending[i];
                if pk == k {
                    self.emcy_pending.remove(i);
                    self.push_emcy(node_id, zone, fault, out);
                } else {
                    i += 1;
                }
            }
            let node = &self.nodes[k];
            if heartbeat_due {
                out.extend(map.encode_heartbeat(node_id, node.state).ok());
            }
            if status_due {
                for z in map.zones_of_node(node_id) {
                    let reported = self.heater_faults[z].map_or(0, HeaterFault::fault_bits);
                    let s = ZoneStatus {
                        zone: z,
                        applied_pct: self.applied[z],
                        output_pct: self.output[z],
                        faults: FaultBits(self.faults[z].0 | reported),
                    };
                    out.extend(map.encode_status(&s).ok());
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn raw() -> HeaterNodesConfigRaw {
        HeaterNodesConfigRaw {
            zones_per_node: 4,
            first_node_id: 1,
            heartbeat_period_s: 0.5,
            status_period_s: 0.1,
            rate_limit_pct_per_s: 10.0,
            output_tau_s: 0.0,
            initial_applied_pct: 20.0,
            boot_operational: true,
        }
    }

    fn nodes() -> HeaterNodes {
        HeaterNodes::new(raw().validate(6, "plant.heaters").unwrap())
    }

    fn command(h: &mut HeaterNodes, pct: &[f64]) {
        let map = *h.zone_map();
        let mut frames = vec![CanFrame::new_standard(0, &[]).unwrap(); map.setpoint_frame_count()];
        let n = map.encode_setpoints(pct, &mut frames).unwrap();
        for f in &frames[..n] {
            h.on_frame(f);
        }
    }

    fn decode_all(h: &HeaterNodes, out: &[CanFrame]) -> Vec<DieBoltMessage> {
        out.iter()
            .map(|f| h.zone_map().decode(f).unwrap())
            .collect()
    }

    #[test]
    fn a_node_boots_pre_operational_and_takes_setpoints_once_started() {
        let mut r = raw();
        r.boot_operational = false;
        let mut h = HeaterNodes::new(r.validate(6, "plant.heaters").unwrap());
        let mut out = Vec::new();
        h.step(0.6, &mut out);
        let msgs = decode_all(&h, &out);
        assert!(msgs.contains(&DieBoltMessage::Heartbeat {
            node: 1,
            state: NmtState::BootUp
        }));
        assert_eq!(h.nmt_state(1), Some(NmtState::PreOperational));
        assert!(
            !msgs.iter().any(|m| matches!(m, DieBoltMessage::Status(_))),
            "no PDOs before Operational"
        );
        command(&mut h, &[80.0; 6]);
        h.step(1.0, &mut out);
        assert_eq!(
            h.applied_pct()[0],
            20.0,
            "setpoints ignored while pre-operational"
        );
        h.on_frame(&CanFrame::new_standard(NMT_COMMAND_COB_ID, &[0x01, 1]).unwrap());
        assert_eq!(h.nmt_state(1), Some(NmtState::Operational));
        assert_eq!(
            h.nmt_state(2),
            Some(NmtState::PreOperational),
            "addressed to node 1 only"
        );
        command(&mut h, &[80.0; 6]);
        h.step(1.0, &mut out);
        assert_eq!(h.applied_pct()[0], 30.0);
        assert_eq!(h.applied_pct()[4], 20.0, "node 2 still pre-operational");
    }

    #[test]
    fn config_errors_name_the_key() {
        let mut r = raw();
        r.rate_limit_pct_per_s = -1.0;
        let e = r.validate(6, "plant.heaters").unwrap_err();
        assert_eq!(
            e.to_string(),
            "plant.heaters.rate_limit_pct_per_s: must be a positive number, got -1"
        );
        let mut r = raw();
        r.zones_per_node = 0;
        let e = r.validate(6, "plant.heaters").unwrap_err();
        assert_eq!(
            e.to_string(),
            "plant.heaters.zones_per_node: must be 1..=16, got 0"
        );
        // 200 zones at one per node need ids beyond 127: the fix is more zones per node.
        let mut r = raw();
        r.zones_per_node = 1;
        let e = r.validate(200, "plant.heaters").unwrap_err().to_string();
        assert!(
            e.starts_with("plant.heaters.zones_per_node: 200 zones need node ids up to 200"),
            "{e}"
        );
    }

    #[test]
    fn applied_follows_command_at_its_rate_limit() {
        let mut h = nodes();
        let mut out = Vec::new();
        h.step(0.01, &mut out); // boot: Operational
        command(&mut h, &[80.0, 20.0, 0.0, 25.0, 21.0, 20.0]);
        h.step(1.0, &mut out);
        assert_eq!(&h.applied_pct()[..5], &[30.0, 20.0, 10.0, 25.0, 21.0]);
        for _ in 0..10 {
            h.step(1.0, &mut out);
        }
        assert_eq!(h.applied_pct()[0], 80.0);
        assert_eq!(h.applied_pct()[2], 0.0);
    }

    #[test]
    fn boots_then_reports_heartbeat_and_status_at_their_periods() {
        let mut h = nodes();
        let mut out = Vec::new();
        h.step(0.05, &mut out);
        let msgs = decode_all(&h, &out);
        assert!(msgs.contains(&DieBoltMessage::Heartbeat {
            node: 1,
            state: NmtState::BootUp
        }));
        assert_eq!(
            msgs.iter()
                .filter(|m| matches!(m, DieBoltMessage::Status(_)))
                .count(),
            6
        );
        out.clear();
        for _ in 0..100 {
            h.step(0.01, &mut out); // one more second
        }
        let msgs = decode_all(&h, &out);
        let hb = msgs
            .iter()
            .filter(|m| {
                matches!(
                    m,
                    DieBoltMessage::Heartbeat {
                        state: NmtState::Operational,
                        ..
                    }
                )
            })
            .count();
        let st = msgs
            .iter()
            .filter(|m| matches!(m, DieBoltMessage::Status(_)))
            .count();
        assert_eq!(hb, 2 * 2, "two nodes, every 0.5 s");
        assert!((58..=62).contains(&st), "6 zones every 0.1 s: {st}");
    }

    #[test]
    fn stopped_node_ignores_setpoints_and_sends_no_status() {
        let mut h = nodes();
        let mut out = Vec::new();
        h.step(0.01, &mut out);
        h.on_frame(&CanFrame::new_standard(NMT_COMMAND_COB_ID, &[0x02, 2]).unwrap());
        assert_eq!(h.nmt_state(2), Some(NmtState::Stopped));
        command(&mut h, &[50.0; 6]);
        assert_eq!(h.commanded_pct(), &[50.0, 50.0, 50.0, 50.0, 20.0, 20.0]);
        assert_eq!(h.counters().ignored_not_operational, 1);
        out.clear();
        h.step(0.2, &mut out);
        for m in decode_all(&h, &out) {
            if let DieBoltMessage::Status(s) = m {
                assert!(s.zone < 4, "node 2 is stopped: {s:?}");
            }
        }
    }

    #[test]
    fn stuck_zone_ignores_setpoints_and_silent_node_sends_nothing() {
        let mut h = nodes();
        let mut out = Vec::new();
        h.step(0.01, &mut out);
        h.set_stuck(1, true);
        h.set_silent(2, true);
        command(&mut h, &[60.0; 6]);
        out.clear();
        h.step(1.0, &mut out);
        assert_eq!(h.applied_pct()[1], 20.0);
        assert_eq!(h.applied_pct()[0], 30.0);
        assert_eq!(
            h.applied_pct()[5],
            30.0,
            "a silent node's heaters still work"
        );
        assert!(
            out.iter().all(|f| f.id() & 0x7F == 1),
            "only node 1 transmits"
        );
    }

    fn emergencies(h: &HeaterNodes, out: &[CanFrame]) -> Vec<Emergency> {
        decode_all(h, out)
            .into_iter()
            .filter_map(|m| match m {
                DieBoltMessage::Emergency(e) => Some(e),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_heater_fault_is_reported_by_emergency_and_reset_when_it_goes() {
        let mut h = nodes();
        let mut out = Vec::new();
        h.step(0.01, &mut out);
        out.clear();
        h.set_heater_fault(5, Some(HeaterFault::OverTemperature));
        h.set_heater_fault(5, Some(HeaterFault::OverTemperature)); // no change: no second EMCY
        h.step(0.1, &mut out);
        let e = emergencies(&h, &out);
        assert_eq!(
            e,
            [Emergency {
                node: 2,
                code: EmcyCode::OVER_TEMPERATURE,
                register: error_register::GENERIC | error_register::TEMPERATURE,
                target: EmcyTarget::Zone(5),
            }]
        );
        let status = decode_all(&h, &out).into_iter().find_map(|m| match m {
            DieBoltMessage::Status(s) if s.zone == 5 => Some(s),
            _ => None,
        });
        assert_eq!(
            status.map(|s| s.faults.0),
            Some(FaultBits::OVER_TEMPERATURE),
            "the status carries the fault while it stands"
        );
        out.clear();
        h.step(0.1, &mut out);
        assert!(
            emergencies(&h, &out).is_empty(),
            "an emergency is an event, sent once"
        );
        // A second fault on the node: the register has both classes; then both go.
        h.set_heater_fault(4, Some(HeaterFault::OpenCircuit));
        h.step(0.1, &mut out);
        assert_eq!(emergencies(&h, &out)[0].register, 0x0B);
        out.clear();
        h.set_heater_fault(4, None);
        h.set_heater_fault(5, None);
        h.step(0.1, &mut out);
        let e = emergencies(&h, &out);
        assert_eq!(e.len(), 2);
        assert!(
            e.iter()
                .all(|e| e.code == EmcyCode::ERROR_RESET && e.register == 0)
        );
        assert_eq!(h.counters().emcy_sent, 4);
    }

    #[test]
    fn a_rebooted_node_reports_its_standing_faults_again() {
        let mut h = nodes();
        let mut out = Vec::new();
        h.set_heater_fault(1, Some(HeaterFault::OpenCircuit));
        h.step(0.01, &mut out);
        assert_eq!(emergencies(&h, &out).len(), 1, "reported once at boot");
        h.on_frame(&CanFrame::new_standard(NMT_COMMAND_COB_ID, &[0x81, 1]).unwrap());
        out.clear();
        h.step(0.01, &mut out);
        let msgs = decode_all(&h, &out);
        let boot = msgs.iter().position(|m| {
            *m == DieBoltMessage::Heartbeat {
                node: 1,
                state: NmtState::BootUp,
            }
        });
        let emcy = msgs.iter().position(
            |m| matches!(m, DieBoltMessage::Emergency(e) if e.target == EmcyTarget::Zone(1)),
        );
        assert!(
            boot.is_some() && emcy > boot,
            "boot-up, then the fault anew: {msgs:?}"
        );
        // A silent node's emergency is lost, as on a bus it cannot reach.
        h.set_silent(2, true);
        h.set_heater_fault(5, Some(HeaterFault::OverTemperature));
        out.clear();
        h.step(0.1, &mut out);
        h.set_silent(2, false);
        h.step(0.1, &mut out);
        assert!(emergencies(&h, &out).is_empty());
    }
}
