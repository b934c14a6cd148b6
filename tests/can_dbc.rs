//! The shipped `runtime-config/diebolt.dbc` is `filmcd dbc --config runtime-config/line.toml`,
//! and, parsed with `can-dbc`, agrees with the Rust encoder/decoder in
//! `filmcd_core::wire::diebolt`: ids, start bits, lengths, factors and ranges, so a standard DBC
//! tool decodes exactly what the runtime sends.

use can_dbc::{
    ByteOrder, Dbc, Message, MessageId, MultiplexIndicator, NumericValue, Signal, ValueType,
};
use filmcd::can::CanFrame;
use filmcd_core::wire::diebolt::{
    COUNTS_PER_PCT, DieBoltMessage, EMCY_COB_BASE, EmcyCode, EmcyTarget, Emergency, FaultBits,
    HEARTBEAT_COB_BASE, NmtState, RPDO_COB_BASE, SETPOINT_RAW_MAX, TPDO1_COB_BASE, ZoneMap,
    ZoneStatus,
};

/// The shipped line the DBC describes: 49 zones, 8 per node from node id 1 (7 nodes, the last
/// with one zone).
fn map() -> ZoneMap {
    ZoneMap::new(49, 8, 1).unwrap()
}

fn shipped_dbc_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("runtime-config/diebolt.dbc")
}

#[test]
fn shipped_dbc_is_the_output_of_filmcd_dbc_for_the_shipped_line() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_filmcd"))
        .args(["dbc", "--config"])
        .arg(root.join("runtime-config/line.toml"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let shipped = std::fs::read_to_string(shipped_dbc_path()).unwrap();
    assert!(
        String::from_utf8_lossy(&out.stdout) == shipped,
        "runtime-config/diebolt.dbc is stale: regenerate it with \
         `filmcd dbc --config runtime-config/line.toml --out runtime-config/diebolt.dbc`"
    );
    // Every node of the line, not a sample of them.
    let dbc = dbc();
    for n in map().node_ids() {
        assert!(
            dbc.nodes
                .iter()
                .any(|x| format!("{x:?}").contains(&format!("HeaterNode{n}"))),
            "node {n} missing"
        );
    }
}

fn dbc() -> Dbc {
    let text = std::fs::read_to_string(shipped_dbc_path()).unwrap();
    Dbc::try_from(text.as_str()).unwrap()
}

fn message(dbc: &Dbc, id: u32) -> &Message {
    dbc.messages
        .iter()
        .find(|m| m.id == MessageId::Standard(id as u16))
        .unwrap_or_else(|| panic!("DBC has no message {id:#X}"))
}

fn num(v: NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

/// Generic DBC decoding of one little-endian unsigned signal: what a DBC tool computes.
fn dbc_value(sig: &Signal, data: &[u8]) -> f64 {
    assert_eq!(sig.byte_order, ByteOrder::LittleEndian, "{}", sig.name);
    assert_eq!(sig.value_type, ValueType::Unsigned, "{}", sig.name);
    let mut word = [0u8; 8];
    word[..data.len()].copy_from_slice(data);
    let raw = (u64::from_le_bytes(word) >> sig.start_bit) & ((1u64 << sig.size) - 1);
    raw as f64 * sig.factor + sig.offset
}

fn signal<'a>(m: &'a Message, name: &str) -> &'a Signal {
    m.signals
        .iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("{} has no signal {name}", m.name))
}

fn assert_pct_signal(sig: &Signal) {
    assert_eq!(sig.size, 16, "{}", sig.name);
    assert!(
        (sig.factor - 1.0 / COUNTS_PER_PCT).abs() < 1e-15,
        "{}",
        sig.name
    );
    assert_eq!(sig.offset, 0.0);
    assert_eq!(num(sig.min), 0.0);
    assert_eq!(num(sig.max), f64::from(SETPOINT_RAW_MAX) / COUNTS_PER_PCT);
    assert_eq!(sig.unit, "%");
}

#[test]
fn dbc_lists_exactly_the_messages_of_the_zone_map() {
    let dbc = dbc();
    let map = map();
    let mut want: Vec<u32> = vec![filmcd_core::wire::diebolt::NMT_COB_ID];
    for node in map.node_ids() {
        let n = u32::from(node);
        let rpdos = map.zones_of_node(node).len().div_ceil(4);
        want.extend(RPDO_COB_BASE[..rpdos].iter().map(|b| b + n));
        want.push(TPDO1_COB_BASE + n);
        want.push(EMCY_COB_BASE + n);
        want.push(HEARTBEAT_COB_BASE + n);
    }
    let mut have: Vec<u32> = dbc.messages.iter().map(|m| m.id.raw()).collect();
    want.sort_unstable();
    have.sort_unstable();
    assert_eq!(have, want);
}

#[test]
fn setpoint_rpdos_decode_the_same_in_dbc_and_rust() {
    let dbc = dbc();
    let map = map();
    let pct: Vec<f64> = (0..49).map(|z| (z as f64 * 7.31 + 0.004) % 100.0).collect();
    let mut frames = vec![CanFrame::new_standard(0, &[]).unwrap(); map.setpoint_frame_count()];
    let n = map.encode_setpoints(&pct, &mut frames).unwrap();
    assert_eq!(
        n,
        6 * 2 + 1,
        "two RPDOs per full node, one for the last node's zone"
    );
    for f in &frames[..n] {
        let m = message(&dbc, f.id());
        assert_eq!(u64::from(f.len()), m.size, "{}", m.name);
        let Ok(DieBoltMessage::Setpoints {
            first_zone, count, ..
        }) = map.decode(f)
        else {
            panic!("not a setpoint frame");
        };
        let node = map.node_of_zone(first_zone).unwrap();
        for k in 0..count {
            let zone = first_zone + k;
            let within = zone % 8;
            let sig = signal(m, &format!("Node{node}_Zone{within:02}_Setpoint"));
            assert_pct_signal(sig);
            assert_eq!(sig.start_bit, 16 * k as u64, "{}", sig.name);
            let dbc_pct = dbc_value(sig, f.data());
            assert!(
                (dbc_pct - pct[zone]).abs() <= 0.005 + 1e-9,
                "{}: {dbc_pct} vs {}",
                sig.name,
                pct[zone]
            );
        }
    }
}

#[test]
fn multiplexed_status_tpdo_decodes_the_same_in_dbc_and_rust() {
    let dbc = dbc();
    let map = map();
    for zone in [0usize, 5, 7, 8, 47, 48] {
        let s = ZoneStatus {
            zone,
            applied_pct: 12.34 + zone as f64,
            output_pct: 99.99 - zone as f64,
            faults: FaultBits(FaultBits::STUCK | FaultBits::SENSOR_FAULT),
        };
        let f = map.encode_status(&s).unwrap();
        let m = message(&dbc, f.id());
        assert_eq!(u64::from(f.len()), m.size);
        let node = map.node_of_zone(zone).unwrap();
        let mux = signal(m, &format!("Node{node}_StatusZone"));
        assert_eq!(mux.multiplexer_indicator, MultiplexIndicator::Multiplexor);
        let index = dbc_value(mux, f.data()) as u64;
        assert_eq!(index, (zone % 8) as u64);
        let active: Vec<&Signal> = m
            .signals
            .iter()
            .filter(|s| s.multiplexer_indicator == MultiplexIndicator::MultiplexedSignal(index))
            .collect();
        assert_eq!(active.len(), 3, "applied, output, faults for mux {index}");
        let prefix = format!("Node{node}_Zone{index:02}_");
        let applied = signal(m, &format!("{prefix}Applied"));
        let output = signal(m, &format!("{prefix}Output"));
        let faults = signal(m, &format!("{prefix}Faults"));
        assert_pct_signal(applied);
        assert_pct_signal(output);
        assert!((dbc_value(applied, f.data()) - s.applied_pct).abs() < 0.005 + 1e-9);
        assert!((dbc_value(output, f.data()) - s.output_pct).abs() < 0.005 + 1e-9);
        assert_eq!(dbc_value(faults, f.data()), f64::from(s.faults.0));
        assert_eq!(
            map.decode(&f).unwrap(),
            DieBoltMessage::Status(ZoneStatus {
                applied_pct: (s.applied_pct * 100.0).round() / 100.0,
                output_pct: (s.output_pct * 100.0).round() / 100.0,
                ..s
            })
        );
    }
}

#[test]
fn heartbeat_nmt_states_match_the_dbc_value_table() {
    let dbc = dbc();
    let map = map();
    for node in map.node_ids() {
        for state in [
            NmtState::BootUp,
            NmtState::Stopped,
            NmtState::Operational,
            NmtState::PreOperational,
        ] {
            let f = map.encode_heartbeat(node, state).unwrap();
            let m = message(&dbc, f.id());
            assert_eq!(u64::from(f.len()), m.size);
            let sig = signal(m, &format!("Node{node}_NmtState"));
            assert_eq!(dbc_value(sig, f.data()), f64::from(state.code()));
        }
    }
    let desc = dbc
        .value_descriptions
        .iter()
        .find(|v| format!("{v:?}").contains("Node1_NmtState"))
        .expect("value table for Node1_NmtState");
    let text = format!("{desc:?}");
    for name in ["BootUp", "Stopped", "Operational", "PreOperational"] {
        assert!(text.contains(name), "{name} missing in {text}");
    }
}

#[test]
fn emergency_messages_decode_the_same_in_dbc_and_rust() {
    let dbc = dbc();
    let map = map();
    for (zone, code, register) in [
        (11usize, EmcyCode::OVER_TEMPERATURE, 0x09u8),
        (48, EmcyCode::OPEN_HEATER_CIRCUIT, 0x03),
        (0, EmcyCode::ERROR_RESET, 0),
    ] {
        let e = Emergency {
            node: map.node_of_zone(zone).unwrap(),
            code,
            register,
            target: EmcyTarget::Zone(zone),
        };
        let f = map.encode_emcy(&e).unwrap();
        let m = message(&dbc, f.id());
        assert_eq!(u64::from(f.len()), m.size, "{}", m.name);
        let n = e.node;
        let value = |s: &str| dbc_value(signal(m, &format!("Node{n}_{s}")), f.data());
        assert_eq!(value("EmcyErrorCode"), f64::from(code.0));
        assert_eq!(value("EmcyErrorRegister"), f64::from(register));
        assert_eq!(value("EmcyZone"), (zone % 8) as f64);
        assert_eq!(map.decode(&f), Ok(DieBoltMessage::Emergency(e)));
    }
    let desc = dbc
        .value_descriptions
        .iter()
        .find(|v| format!("{v:?}").contains("Node2_EmcyErrorCode"))
        .expect("value table for Node2_EmcyErrorCode");
    let text = format!("{desc:?}");
    for name in [
        "error reset",
        "heater over-temperature",
        "open heater circuit",
    ] {
        assert!(text.contains(name), "{name} missing in {text}");
    }
}

/// A line whose `[line_signals]` take the PLC's status from the bus: `filmcd dbc` adds its
/// message, and a DBC tool decodes it as the writer does.
#[test]
fn line_plc_status_decodes_the_same_in_dbc_and_rust() {
    use filmcd_core::wire::line_plc::{LinePlc, LineStatus};
    let dir = std::env::temp_dir().join(format!("filmcd-dbc-plc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut rt: toml::Table = std::fs::read_to_string(root.join("runtime-config/line.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let mut ls = toml::Table::new();
    ls.insert("source".into(), "can".into());
    ls.insert("plc_node_id".into(), 100.into());
    rt.insert("line_signals".into(), ls.into());
    let cfg = dir.join("line.toml");
    std::fs::write(&cfg, toml::to_string(&rt).unwrap()).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_filmcd"))
        .args(["dbc", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let dbc = Dbc::try_from(text.as_str()).unwrap();
    let plc = LinePlc::new(100).unwrap();
    let m = message(&dbc, plc.cob_id());
    assert_eq!(m.size, 8);
    let status = LineStatus {
        speed_m_min: Some(181.7),
        draw: Some(3.2),
        running: true,
        sheet_break: false,
        gauge_on_sheet: true,
        counter: 77,
    };
    let f = plc.encode(&status).unwrap();
    let got = |name: &str| dbc_value(signal(m, name), f.data());
    assert!((got("LineSpeed") - 181.7).abs() < 0.051);
    assert!((got("LineDraw") - 3.2).abs() < 0.0006);
    assert_eq!(
        (got("LineRunning"), got("SheetBreak"), got("GaugeOnSheet")),
        (1.0, 0.0, 1.0)
    );
    assert_eq!(got("LineAliveCounter"), 77.0);
    for s in &m.signals {
        let v = dbc_value(s, f.data());
        assert!(v >= num(s.min) && v <= num(s.max), "{} = {v}", s.name);
    }
    // The heaters' messages are all still there beside it.
    assert_eq!(dbc.messages.len(), 1 + 7 * 3 + 13 + 1, "{text}");
}
