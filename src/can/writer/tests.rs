//! Behaviour tests of the die-bolt writer over the in-memory bus.

use super::BoltWriter;
use crate::can::memory::{MemoryBus, MemoryHub};
use crate::can::{CanBus, CanFrame};
use crate::config::writer::{BoltWriterConfig, BoltWriterConfigRaw};
use filmcd_core::wire::diebolt::{
    DieBoltMessage, EmcyCode, EmcyTarget, Emergency, FaultBits, NmtState, ZoneMap, ZoneStatus,
    error_register,
};

fn raw_cfg() -> BoltWriterConfigRaw {
    BoltWriterConfigRaw {
        zones: 10,
        zones_per_node: 4,
        first_node_id: 5,
        max_move_pct_per_write: 2.0,
        write_every_cycles: 1,
        heartbeat_timeout_cycles: 5,
        startup_timeout_cycles: 3,
        reconnect_backoff_min_cycles: 2,
        reconnect_backoff_max_cycles: 8,
        safe_start_pct: 30.0,
        setpoint_min_pct: 0.0,
        setpoint_max_pct: 100.0,
    }
}

fn cfg() -> BoltWriterConfig {
    raw_cfg().validate("can.writer").unwrap()
}

/// The heater side of the test: a bus endpoint that reads setpoints and sends status.
struct Nodes {
    map: ZoneMap,
    bus: MemoryBus,
    last: Vec<Option<f64>>,
}

impl Nodes {
    fn new(map: ZoneMap, bus: MemoryBus) -> Self {
        Self {
            last: vec![None; map.zones()],
            map,
            bus,
        }
    }

    fn status(&mut self, zone: usize, applied: f64) {
        let s = ZoneStatus {
            zone,
            applied_pct: applied,
            output_pct: applied,
            faults: FaultBits(0),
        };
        self.bus.send(&self.map.encode_status(&s).unwrap()).unwrap();
    }

    fn emcy(&mut self, node: u8, code: EmcyCode, target: EmcyTarget) {
        let register = if code.is_reset() {
            0
        } else {
            error_register::GENERIC | error_register::TEMPERATURE
        };
        let e = Emergency {
            node,
            code,
            register,
            target,
        };
        self.bus.send(&self.map.encode_emcy(&e).unwrap()).unwrap();
    }

    fn heartbeat(&mut self, node: u8, state: NmtState) {
        self.bus
            .send(&self.map.encode_heartbeat(node, state).unwrap())
            .unwrap();
    }

    /// Reads everything the writer sent; returns how many setpoint frames arrived.
    fn read(&mut self) -> usize {
        let mut frames = 0;
        while let Some(f) = self.bus.try_recv().unwrap() {
            if let Ok(DieBoltMessage::Setpoints {
                first_zone,
                count,
                pct,
            }) = self.map.decode(&f)
            {
                frames += 1;
                for (slot, &v) in self.last[first_zone..first_zone + count]
                    .iter_mut()
                    .zip(&pct)
                {
                    *slot = Some(v);
                }
            }
        }
        frames
    }
}

fn setup() -> (BoltWriter, MemoryBus, Nodes) {
    let hub = MemoryHub::new(4096);
    let writer_bus = hub.endpoint();
    let nodes = Nodes::new(cfg().zone_map, hub.endpoint());
    (BoltWriter::new(cfg()).unwrap(), writer_bus, nodes)
}

fn none(n: usize) -> Vec<Option<f64>> {
    vec![None; n]
}

#[test]
fn config_errors_name_the_key_path() {
    let mut raw = raw_cfg();
    raw.max_move_pct_per_write = -5.0;
    let e = raw.validate("can.writer").unwrap_err();
    assert_eq!(
        e.to_string(),
        "can.writer.max_move_pct_per_write: must be a number in (0, 100], got -5"
    );
    let mut raw = raw_cfg();
    raw.safe_start_pct = f64::NAN;
    assert_eq!(raw.validate("w").unwrap_err().key, "w.safe_start_pct");
    let mut raw = raw_cfg();
    raw.zones_per_node = 20;
    assert_eq!(
        raw.validate("w").unwrap_err().to_string(),
        "w.zones_per_node: must be 1..=16, got 20"
    );
    let mut raw = raw_cfg();
    raw.reconnect_backoff_max_cycles = 1;
    assert_eq!(
        raw.validate("w").unwrap_err().key,
        "w.reconnect_backoff_max_cycles"
    );
    let toml_text = "zones = 10\nzones_per_node = 4\nfirst_node_id = 5\nmax_move_pct_per_write = 2.0\n\
        write_every_cycles = 1\nheartbeat_timeout_cycles = 5\nstartup_timeout_cycles = 3\n\
        reconnect_backoff_min_cycles = 2\nreconnect_backoff_max_cycles = 8\nsafe_start_pct = 30.0\n\
        setpoint_min_pct = 0.0\nsetpoint_max_pct = 100.0\n";
    assert!(
        toml::from_str::<BoltWriterConfigRaw>(toml_text).is_ok(),
        "the complete table parses"
    );
    let toml_text = format!("{toml_text}bogus = 1\n");
    assert!(
        toml::from_str::<BoltWriterConfigRaw>(&toml_text).is_err(),
        "unknown keys are rejected"
    );
}

#[test]
fn bumpless_start_waits_for_status_and_starts_from_applied() {
    let (mut w, mut bus, mut nodes) = setup();
    let target = vec![90.0; 10];
    let r = w.on_cycle(0, Some(&target), &none(10), false, &mut bus);
    assert!(!r.started && !r.wrote);
    for z in 0..10 {
        nodes.status(z, 40.0 + z as f64);
    }
    let r = w.on_cycle(1, Some(&target), &none(10), false, &mut bus);
    assert!(r.started && r.wrote && !r.alarms.startup_incomplete);
    nodes.read();
    for z in 0..10 {
        // Started at applied, then one move of at most 2 % toward 90 %.
        let sent = nodes.last[z].unwrap();
        assert!(
            (sent - (40.0 + z as f64 + 2.0)).abs() < 1e-9,
            "zone {z}: {sent}"
        );
    }
}

#[test]
fn start_up_lasts_until_pre_operational_nodes_are_started_so_their_zones_are_available() {
    let (mut w, mut bus, mut nodes) = setup();
    // Every zone reports, but its node booted pre-operational (as the plant's heaters do).
    for z in 0..10 {
        nodes.status(z, 50.0);
    }
    for node in 5..=7 {
        nodes.heartbeat(node, NmtState::PreOperational);
    }
    let r = w.on_cycle(0, None, &none(10), false, &mut bus);
    assert!(
        !r.started,
        "not started while its nodes process no setpoints"
    );
    assert_eq!(nmt_starts_to(&mut nodes, 6), 1, "the node is started");
    for node in 5..=7 {
        nodes.heartbeat(node, NmtState::Operational);
    }
    let r = w.on_cycle(1, None, &none(10), false, &mut bus);
    assert!(r.started && !r.alarms.startup_incomplete);
    assert!(
        r.zone_available.iter().all(|&a| a),
        "available as it starts"
    );
}

#[test]
fn zones_without_status_at_startup_timeout_start_safe_and_alarm() {
    let (mut w, mut bus, mut nodes) = setup();
    for z in 0..8 {
        nodes.status(z, 50.0);
    }
    let hold_targets = none(10);
    for c in 0..3 {
        assert!(
            !w.on_cycle(c, None, &hold_targets, false, &mut bus).started,
            "cycle {c}"
        );
    }
    let r = w.on_cycle(3, None, &hold_targets, false, &mut bus);
    assert!(r.started && r.alarms.startup_incomplete);
    assert_eq!(&r.alarms.started_from_safe[7..], &[false, true, true]);
    assert_eq!(r.sent_pct[7], 50.0);
    assert_eq!(&r.sent_pct[8..], &[30.0, 30.0]);
}

fn started() -> (BoltWriter, MemoryBus, Nodes) {
    let (mut w, mut bus, mut nodes) = setup();
    for z in 0..10 {
        nodes.status(z, 50.0);
    }
    for node in 5..=7 {
        nodes.heartbeat(node, NmtState::Operational);
    }
    w.on_cycle(0, None, &none(10), false, &mut bus);
    nodes.read();
    (w, bus, nodes)
}

#[test]
fn limits_and_max_move_per_write_are_applied() {
    let (mut w, mut bus, mut nodes) = started();
    let mut target = vec![150.0; 10];
    target[1] = -20.0;
    target[2] = 50.5;
    let mut seen = Vec::new();
    for c in 1..=40 {
        all_alive(&mut nodes);
        seen.push(
            w.on_cycle(c, Some(&target), &none(10), false, &mut bus)
                .sent_pct
                .clone(),
        );
    }
    assert_eq!(seen[0][0], 52.0);
    assert_eq!(seen[0][1], 48.0);
    assert_eq!(seen[0][2], 50.5);
    let last = seen.last().unwrap();
    assert_eq!((last[0], last[1]), (100.0, 0.0));
    for pair in seen.windows(2) {
        for (now, before) in pair[1].iter().zip(&pair[0]) {
            assert!((now - before).abs() <= 2.0 + 1e-12);
        }
    }
}

#[test]
fn configured_setpoint_limits_bound_every_setpoint_sent() {
    let mut raw = raw_cfg();
    (raw.setpoint_min_pct, raw.setpoint_max_pct) = (20.0, 80.0);
    let mut w = BoltWriter::new(raw.validate("w").unwrap()).unwrap();
    let (_, mut bus, mut nodes) = setup();
    for z in 0..10 {
        nodes.status(z, 50.0);
    }
    for node in 5..=7 {
        nodes.heartbeat(node, NmtState::Operational);
    }
    w.on_cycle(0, None, &none(10), false, &mut bus);
    let mut target = vec![150.0; 10];
    target[1] = -20.0;
    let mut manual = none(10);
    manual[2] = Some(95.0);
    for c in 1..=40 {
        all_alive(&mut nodes);
        w.on_cycle(c, Some(&target), &manual, false, &mut bus);
    }
    let sent = &w.report().sent_pct;
    assert_eq!((sent[0], sent[1], sent[2]), (80.0, 20.0, 80.0));
    assert!(sent.iter().all(|v| (20.0..=80.0).contains(v)));
    raw.safe_start_pct = 10.0;
    assert_eq!(raw.validate("w").unwrap_err().key, "w.safe_start_pct");
    (raw.setpoint_min_pct, raw.setpoint_max_pct) = (60.0, 40.0);
    assert_eq!(raw.validate("w").unwrap_err().key, "w.setpoint_min_pct");
}

#[test]
fn nan_target_keeps_last_value_and_flags_the_zone() {
    let (mut w, mut bus, mut nodes) = started();
    let mut target = vec![51.0; 10];
    target[3] = f64::NAN;
    target[4] = f64::INFINITY;
    let r = w.on_cycle(1, Some(&target), &none(10), false, &mut bus);
    assert_eq!(
        (r.sent_pct[3], r.sent_pct[4], r.sent_pct[5]),
        (50.0, 50.0, 51.0)
    );
    assert!(r.alarms.bad_target[3] && r.alarms.bad_target[4] && !r.alarms.bad_target[5]);
    assert_eq!(r.counters.bad_targets, 2);
    nodes.read();
    assert_eq!(nodes.last[3], Some(50.0));
    // A target vector of the wrong length is bad for every zone, never indexed past.
    let r = w.on_cycle(2, Some(&[1.0, 2.0]), &none(10), false, &mut bus);
    assert!(r.alarms.bad_target.iter().all(|&b| b));
    assert_eq!(r.sent_pct[5], 51.0);
}

#[test]
fn manual_zones_go_to_operator_value_and_hold_freezes_the_rest() {
    let (mut w, mut bus, _nodes) = started();
    let mut manual = none(10);
    manual[2] = Some(51.5);
    let target = vec![60.0; 10];
    let r = w.on_cycle(1, Some(&target), &manual, true, &mut bus);
    assert_eq!(r.sent_pct[2], 51.5, "manual wins over hold");
    assert_eq!(r.sent_pct[0], 50.0, "hold freezes automatic zones");
    let r = w.on_cycle(2, Some(&target), &manual, false, &mut bus);
    assert_eq!((r.sent_pct[0], r.sent_pct[2]), (52.0, 51.5));
}

#[test]
fn setpoints_go_out_once_per_write_period() {
    let mut c = cfg();
    c.write_every_cycles = 3;
    let hub = MemoryHub::new(4096);
    let mut bus = hub.endpoint();
    let mut nodes = Nodes::new(c.zone_map, hub.endpoint());
    let mut w = BoltWriter::new(c).unwrap();
    for z in 0..10 {
        nodes.status(z, 10.0);
    }
    let per_write = w.zone_map().setpoint_frame_count();
    let mut writes = Vec::new();
    for cycle in 0..9 {
        w.on_cycle(cycle, Some(&[20.0; 10]), &none(10), false, &mut bus);
        writes.push(nodes.read());
    }
    assert_eq!(
        writes,
        vec![per_write, 0, 0, per_write, 0, 0, per_write, 0, 0]
    );
    assert_eq!(w.report().counters.frames_sent, 3 * per_write as u64);
}

#[test]
fn silent_node_makes_its_zones_unavailable_until_it_returns() {
    let (mut w, mut bus, mut nodes) = started();
    assert!(w.report().zone_available.iter().all(|&a| a));
    for c in 1..=6 {
        nodes.heartbeat(5, NmtState::Operational);
        nodes.heartbeat(7, NmtState::Operational);
        w.on_cycle(c, None, &none(10), false, &mut bus);
    }
    let r = w.report();
    assert_eq!(
        &r.alarms.node_silent[..],
        &[
            false, false, false, false, true, true, true, true, false, false
        ]
    );
    assert_eq!(&r.zone_available[4..8], &[false; 4]);
    nodes.heartbeat(6, NmtState::Operational);
    let r = w.on_cycle(7, None, &none(10), false, &mut bus);
    assert!(r.zone_available.iter().all(|&a| a));
    assert!(r.alarms.node_silent.iter().all(|&s| !s));
    nodes.heartbeat(6, NmtState::Stopped);
    let r = w.on_cycle(8, None, &none(10), false, &mut bus);
    assert!(
        !r.zone_available[4] && !r.alarms.node_silent[4],
        "stopped node is alive but unavailable"
    );
}

#[test]
fn bus_error_alarms_and_reconnects_with_exponential_backoff() {
    let (mut w, mut bus, _nodes) = started();
    let link = bus.link_switch();
    link.set_up(false);
    let mut attempts = Vec::new();
    let mut failures_before = 0;
    for c in 1..=40 {
        let r = w.on_cycle(c, Some(&[55.0; 10]), &none(10), false, &mut bus);
        assert!(r.alarms.bus_error, "cycle {c}");
        if r.counters.reconnect_failures > failures_before {
            attempts.push(c);
            failures_before = r.counters.reconnect_failures;
        }
    }
    // Error found at cycle 1; tries after 2, then 4, 8, 8 ... cycles.
    assert_eq!(attempts, vec![3, 7, 15, 23, 31, 39]);
    link.set_up(true);
    let mut c = 41;
    while w.report().counters.reconnects == 0 {
        w.on_cycle(c, Some(&[55.0; 10]), &none(10), false, &mut bus);
        c += 1;
    }
    assert_eq!(c, 48, "reconnected on the next scheduled attempt (47)");
    let r = w.on_cycle(c, Some(&[55.0; 10]), &none(10), false, &mut bus);
    assert!(!r.alarms.bus_error && r.wrote);
}

#[test]
fn malformed_and_foreign_frames_are_counted_not_fatal() {
    let (mut w, mut bus, mut nodes) = started();
    let short = CanFrame::new_standard(0x185, &[0, 1]).unwrap();
    let foreign = CanFrame::new_standard(0x123, &[0; 8]).unwrap();
    let other_node = CanFrame::new_standard(0x701, &[5]).unwrap();
    for f in [short, foreign, other_node] {
        nodes.bus.send(&f).unwrap();
    }
    let before = w.report().counters;
    let r = w.on_cycle(1, None, &none(10), false, &mut bus);
    assert_eq!(r.counters.rx_malformed - before.rx_malformed, 1);
    assert_eq!(r.counters.rx_foreign - before.rx_foreign, 2);
    assert!(!r.alarms.bus_error);
}

/// NMT Start commands the writer sent to `node`, read off the nodes' side of the bus (other
/// frames dropped).
fn nmt_starts_to(nodes: &mut Nodes, node: u8) -> usize {
    let mut n = 0;
    while let Some(f) = nodes.bus.try_recv().unwrap() {
        if f.id() == filmcd_core::wire::diebolt::NMT_COB_ID && f.data() == [0x01, node] {
            n += 1;
        }
    }
    n
}

#[test]
fn a_node_that_boots_pre_operational_is_started_and_becomes_available() {
    let (mut w, mut bus, mut nodes) = started();
    // Node 6 (zones 5–8) reboots: boot-up, then pre-operational heartbeats.
    nodes.heartbeat(6, NmtState::BootUp);
    let r = w.on_cycle(10, None, &none(10), false, &mut bus);
    assert!(
        !r.zone_available[4],
        "a booting node processes no setpoints"
    );
    assert_eq!(
        nmt_starts_to(&mut nodes, 6),
        1,
        "started at its boot-up message"
    );
    // Still pre-operational: started again once per heartbeat timeout, not every cycle.
    let timeout = u64::from(cfg().heartbeat_timeout_cycles);
    let mut starts = 0;
    for c in 11..11 + 2 * timeout {
        nodes.heartbeat(6, NmtState::PreOperational);
        nodes.heartbeat(5, NmtState::Operational);
        nodes.heartbeat(7, NmtState::Operational);
        w.on_cycle(c, None, &none(10), false, &mut bus);
        starts += nmt_starts_to(&mut nodes, 6);
    }
    assert!((1..=2).contains(&starts), "{starts} retries in 2 timeouts");
    assert!(!w.report().zone_available[4]);
    // It obeys: Operational, available again, and no more starts.
    nodes.heartbeat(6, NmtState::Operational);
    let c = 11 + 2 * timeout;
    let r = w.on_cycle(c, None, &none(10), false, &mut bus);
    assert!(r.zone_available[4..8].iter().all(|&a| a));
    for c in c + 1..c + 2 * timeout {
        nodes.heartbeat(6, NmtState::Operational);
        w.on_cycle(c, None, &none(10), false, &mut bus);
    }
    assert_eq!(nmt_starts_to(&mut nodes, 6), 0);
    // A stopped node was stopped on purpose: not restarted.
    nodes.heartbeat(7, NmtState::Stopped);
    w.on_cycle(c + 2 * timeout, None, &none(10), false, &mut bus);
    assert_eq!(nmt_starts_to(&mut nodes, 7), 0);
    assert!(w.report().counters.nmt_starts_sent >= 2);
}

/// Heartbeats of every node of the test map (5, 6, 7), Operational.
fn all_alive(nodes: &mut Nodes) {
    for node in 5..=7 {
        nodes.heartbeat(node, NmtState::Operational);
    }
}

/// Regression: a controller that still moves an unavailable zone (seen in the HIL EMCY test)
/// cannot move it on the bus; the writer holds it at its last sent value.
#[test]
fn an_unavailable_zone_keeps_its_last_setpoint_whatever_the_target_asks() {
    let (mut w, mut bus, mut nodes) = started();
    all_alive(&mut nodes);
    let held = w
        .on_cycle(1, Some(&[50.0; 10]), &none(10), false, &mut bus)
        .sent_pct[5];
    nodes.emcy(6, EmcyCode::OVER_TEMPERATURE, EmcyTarget::Zone(5));
    for c in 2..=20 {
        all_alive(&mut nodes);
        let target: Vec<f64> = (0..10).map(|z| 50.0 + (c % 2) as f64 + z as f64).collect();
        let r = w.on_cycle(c, Some(&target), &none(10), false, &mut bus);
        assert!(!r.zone_available[5], "cycle {c}: zone 6 in emergency");
        assert_eq!(
            r.sent_pct[5], held,
            "cycle {c}: zone 6 moved while unavailable"
        );
        assert_ne!(
            r.sent_pct[4], 50.0,
            "cycle {c}: an available zone follows its target"
        );
    }
}

#[test]
fn heater_emergency_holds_its_zone_until_the_node_resets_the_error() {
    let (mut w, mut bus, mut nodes) = started();
    // Zone 6 (node 6, index 1) over temperature.
    nodes.emcy(6, EmcyCode::OVER_TEMPERATURE, EmcyTarget::Zone(5));
    all_alive(&mut nodes);
    let target = vec![60.0; 10];
    let r = w.on_cycle(1, Some(&target), &none(10), false, &mut bus);
    assert_eq!(r.emcy_code[5], EmcyCode::OVER_TEMPERATURE);
    assert_eq!(r.emcy_register[5], 0x09);
    assert!(!r.zone_available[5], "a zone with a standing emergency");
    assert!(r.zone_available[4] && r.zone_available[6], "only its zone");
    assert_eq!(r.counters.emcy_received, 1);
    // The writer's zone availability is what the task holds the zone with; the writer itself
    // keeps sending what it is told, within its limits.
    for c in 2..=5 {
        all_alive(&mut nodes);
        assert!(
            !w.on_cycle(c, None, &none(10), false, &mut bus)
                .zone_available[5]
        );
    }
    nodes.emcy(6, EmcyCode::ERROR_RESET, EmcyTarget::Zone(5));
    all_alive(&mut nodes);
    let r = w.on_cycle(6, None, &none(10), false, &mut bus);
    assert_eq!(r.emcy_code[5], EmcyCode::ERROR_RESET);
    assert_eq!(r.emcy_register[5], 0);
    assert!(r.zone_available.iter().all(|&a| a));
}

#[test]
fn node_wide_emergency_covers_its_zones_and_a_reboot_clears_it() {
    let (mut w, mut bus, mut nodes) = started();
    nodes.emcy(7, EmcyCode(0x5000), EmcyTarget::Node);
    all_alive(&mut nodes);
    let r = w.on_cycle(1, None, &none(10), false, &mut bus);
    assert_eq!(&r.emcy_code[8..], &[EmcyCode(0x5000); 2]);
    assert!(!r.zone_available[8] && !r.zone_available[9] && r.zone_available[7]);
    // A reset of one zone leaves the other standing.
    nodes.emcy(7, EmcyCode::ERROR_RESET, EmcyTarget::Zone(9));
    all_alive(&mut nodes);
    let r = w.on_cycle(2, None, &none(10), false, &mut bus);
    assert_eq!(
        (r.emcy_code[8], r.emcy_code[9]),
        (EmcyCode(0x5000), EmcyCode::ERROR_RESET)
    );
    // The node reboots: its errors went with the reset.
    nodes.heartbeat(7, NmtState::BootUp);
    let r = w.on_cycle(3, None, &none(10), false, &mut bus);
    assert!(r.emcy_code.iter().all(|c| c.is_reset()));
    // A malformed emergency (a zone index past the node's zones) changes nothing.
    let bad = CanFrame::new_standard(0x087, &[0x00, 0x42, 0x09, 3, 0, 0, 0, 0]).unwrap();
    nodes.bus.send(&bad).unwrap();
    let before = w.report().counters.rx_malformed;
    let r = w.on_cycle(4, None, &none(10), false, &mut bus);
    assert_eq!(r.counters.rx_malformed, before + 1);
    assert!(r.emcy_code.iter().all(|c| c.is_reset()));
}

/// The local controller's error frame, as SocketCAN delivers it, injected through the
/// in-memory bus (neither bus-off nor error-passive happens on a loopback link).
fn controller_error(nodes: &mut Nodes, classes: u32, detail: u8) {
    let e = filmcd_core::wire::can::BusErrorFrame {
        classes,
        controller: detail,
        tx_errors: None,
        rx_errors: None,
    };
    nodes.bus.send(&e.encode()).unwrap();
}

#[test]
fn bus_off_drops_the_link_reopens_it_with_growing_backoff_and_clears_on_traffic() {
    use filmcd_core::wire::can::{ControllerState, error};
    let (mut w, mut bus, mut nodes) = started();
    let target = vec![55.0; 10];
    controller_error(&mut nodes, error::CONTROLLER, error::CRTL_TX_PASSIVE);
    let r = w.on_cycle(1, Some(&target), &none(10), false, &mut bus);
    assert_eq!(r.bus_state, ControllerState::Passive);
    assert!(r.wrote, "an error-passive controller still sends");
    nodes.read();
    // Bus-off: nothing is sent until the link is reopened after the backoff (2 cycles).
    controller_error(&mut nodes, error::BUS_OFF, 0);
    let r = w.on_cycle(2, Some(&target), &none(10), false, &mut bus);
    assert_eq!(r.bus_state, ControllerState::BusOff);
    assert_eq!((r.counters.bus_offs, r.counters.error_frames), (1, 2));
    assert!(!r.wrote);
    assert_eq!(nodes.read(), 0, "a bus-off controller sends nothing");
    let reconnects = r.counters.reconnects;
    w.on_cycle(3, Some(&target), &none(10), false, &mut bus);
    assert_eq!(w.report().counters.reconnects, reconnects);
    let r = w.on_cycle(4, Some(&target), &none(10), false, &mut bus);
    assert_eq!(
        r.counters.reconnects,
        reconnects + 1,
        "reopened after 2 cycles"
    );
    assert_eq!(
        r.bus_state,
        ControllerState::BusOff,
        "until the bus proves itself"
    );
    // Bus-off again at once: the next wait is twice as long.
    controller_error(&mut nodes, error::BUS_OFF, 0);
    w.on_cycle(5, Some(&target), &none(10), false, &mut bus);
    let mut reopened = None;
    for c in 6..=12 {
        if w.on_cycle(c, Some(&target), &none(10), false, &mut bus)
            .counters
            .reconnects
            > reconnects + 1
        {
            reopened = Some(c);
            break;
        }
    }
    assert_eq!(reopened, Some(9), "reopened after 4 cycles");
    // The controller restarts and the nodes are heard: error-active, sending again.
    controller_error(&mut nodes, error::RESTARTED, 0);
    all_alive(&mut nodes);
    let r = w.on_cycle(10, Some(&target), &none(10), false, &mut bus);
    assert_eq!(r.bus_state, ControllerState::Active);
    assert!(r.wrote);
    // Frames from the nodes alone also end a bus-off (a restart without its error frame).
    controller_error(&mut nodes, error::BUS_OFF, 0);
    w.on_cycle(11, Some(&target), &none(10), false, &mut bus);
    for c in 12..=20 {
        all_alive(&mut nodes);
        w.on_cycle(c, Some(&target), &none(10), false, &mut bus);
    }
    assert_eq!(w.report().bus_state, ControllerState::Active);
    assert_eq!(w.report().counters.bus_offs, 3);
}
