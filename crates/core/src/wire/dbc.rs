//! The DBC description of a line's die-bolt CAN messages (`filmcd dbc`): every heater node of a
//! [`ZoneMap`], its setpoint RPDOs, its multiplexed status TPDO, its emergency object and its
//! heartbeat, laid out as
//! `super::diebolt` encodes them (`tests/can_dbc.rs` decodes the shipped file with a DBC parser
//! and compares). Text only: the caller writes it where it belongs.

use std::fmt::Write;

use super::line_plc::{LINE_PLC_WIRE_VERSION, LINE_STATUS_DLC, LinePlc, NOT_AVAILABLE};

use super::diebolt::{
    DIEBOLT_WIRE_VERSION, EMCY_COB_BASE, EMCY_DLC, EMCY_WHOLE_NODE, EmcyCode, HEARTBEAT_COB_BASE,
    HEARTBEAT_DLC, NMT_COB_ID, NMT_DLC, NmtCommand, NmtState, RPDO_COB_BASE, RPDO_DLC,
    SETPOINT_UNUSED, STATUS_DLC, TPDO1_COB_BASE, ZONES_PER_RPDO, ZoneMap,
};

/// The DBC text for `map`, ending in a newline.
pub fn dbc(map: &ZoneMap) -> String {
    dbc_for_line(map, None)
}

/// The DBC text for `map` and, where the line has one on this bus, its PLC's status message
/// (`super::line_plc`).
pub fn dbc_for_line(map: &ZoneMap, plc: Option<LinePlc>) -> String {
    let mut out = String::new();
    let mut vals = Vec::new();
    let mut comments = Vec::new();
    // Writing to a String cannot fail.
    let w = &mut out;
    let _ = writeln!(w, "VERSION \"filmcd-diebolt-{DIEBOLT_WIRE_VERSION}\"\n");
    let _ = writeln!(w, "NS_ :\n\nBS_:\n");
    let nodes: Vec<String> = map.node_ids().map(|n| format!("HeaterNode{n}")).collect();
    let plc_node = if plc.is_some() { " LinePLC" } else { "" };
    let _ = writeln!(w, "BU_: Writer {}{plc_node}\n", nodes.join(" "));
    let nmt = [
        NmtState::BootUp,
        NmtState::Stopped,
        NmtState::Operational,
        NmtState::PreOperational,
    ]
    .map(|s| format!("{} \"{s:?}\"", s.code()))
    .join(" ");
    // The writer is the NMT master: it starts nodes that boot or fall back to pre-operational.
    let _ = writeln!(w, "BO_ {NMT_COB_ID} NMT_Command: {NMT_DLC} Writer");
    let _ = writeln!(
        w,
        " SG_ NMT_CommandSpecifier : 0|8@1+ (1,0) [0|255] \"\" {}",
        nodes.join(",")
    );
    let _ = writeln!(
        w,
        " SG_ NMT_NodeId : 8|8@1+ (1,0) [0|127] \"\" {}\n",
        nodes.join(",")
    );
    let cmds = NmtCommand::ALL
        .map(|c| format!("{} \"{c:?}\"", c.code()))
        .join(" ");
    vals.push(format!("VAL_ {NMT_COB_ID} NMT_CommandSpecifier {cmds} ;"));
    for n in map.node_ids() {
        let node = format!("HeaterNode{n}");
        let count = map.zones_of_node(n).len();
        for (r, first) in (0..count).step_by(ZONES_PER_RPDO).enumerate() {
            let cob = RPDO_COB_BASE[r] + u32::from(n);
            let _ = writeln!(
                w,
                "BO_ {cob} Setpoints_RPDO{}_Node{n}: {RPDO_DLC} Writer",
                r + 1
            );
            for zone in first..(first + ZONES_PER_RPDO).min(count) {
                let sig = format!("Node{n}_Zone{zone:02}_Setpoint");
                let bit = 16 * (zone - first);
                let _ = writeln!(w, " SG_ {sig} : {bit}|16@1+ (0.01,0) [0|100] \"%\" {node}");
                vals.push(format!("VAL_ {cob} {sig} {SETPOINT_UNUSED} \"Unused\" ;"));
            }
            let _ = writeln!(w);
        }
        let cob = TPDO1_COB_BASE + u32::from(n);
        let _ = writeln!(w, "BO_ {cob} Status_TPDO1_Node{n}: {STATUS_DLC} {node}");
        let _ = writeln!(
            w,
            " SG_ Node{n}_StatusZone M : 0|8@1+ (1,0) [0|{}] \"\" Writer",
            count - 1
        );
        for z in 0..count {
            for (what, bit) in [("Applied", 8), ("Output", 24)] {
                let _ = writeln!(
                    w,
                    " SG_ Node{n}_Zone{z:02}_{what} m{z} : {bit}|16@1+ (0.01,0) [0|100] \"%\" Writer"
                );
            }
            let _ = writeln!(
                w,
                " SG_ Node{n}_Zone{z:02}_Faults m{z} : 40|8@1+ (1,0) [0|255] \"\" Writer"
            );
        }
        let _ = writeln!(w);
        let emcy = EMCY_COB_BASE + u32::from(n);
        let _ = writeln!(w, "BO_ {emcy} EMCY_Node{n}: {EMCY_DLC} {node}");
        for (sig, bits, max) in [
            ("EmcyErrorCode", "0|16", 65535),
            ("EmcyErrorRegister", "16|8", 255),
            ("EmcyZone", "24|8", 255),
        ] {
            let _ = writeln!(
                w,
                " SG_ Node{n}_{sig} : {bits}@1+ (1,0) [0|{max}] \"\" Writer"
            );
        }
        let _ = writeln!(w);
        let codes = [
            EmcyCode::ERROR_RESET,
            EmcyCode::OPEN_HEATER_CIRCUIT,
            EmcyCode::OVER_TEMPERATURE,
        ]
        .map(|c| format!("{} \"{}\"", c.0, c.meaning()))
        .join(" ");
        vals.push(format!("VAL_ {emcy} Node{n}_EmcyErrorCode {codes} ;"));
        vals.push(format!(
            "VAL_ {emcy} Node{n}_EmcyZone {EMCY_WHOLE_NODE} \"WholeNode\" ;"
        ));
        let hb = HEARTBEAT_COB_BASE + u32::from(n);
        let _ = writeln!(w, "BO_ {hb} Heartbeat_Node{n}: {HEARTBEAT_DLC} {node}");
        let _ = writeln!(
            w,
            " SG_ Node{n}_NmtState : 0|8@1+ (1,0) [0|127] \"\" Writer\n"
        );
        vals.push(format!("VAL_ {hb} Node{n}_NmtState {nmt} ;"));
        comments.push(format!(
            "CM_ BO_ {cob} \"Zone status, multiplexed by zone index within node {n}; fault bits: 1 stuck, 2 over-temperature, 4 sensor fault, 8 open circuit\";"
        ));
        comments.push(format!(
            "CM_ BO_ {emcy} \"Emergency (CiA 301) of node {n}: error code, error register (object 0x1001), zone index within the node (255: the whole node); bytes 4-7 reserved. Error code 0 resets the zone's (or node's) error.\";"
        ));
    }
    if let Some(p) = plc {
        line_status(w, p, &mut comments);
    }
    let _ = writeln!(
        w,
        "CM_ \"filmcd die-bolt heaters, CANopen CiA 301 predefined connection set: RPDO1..4 \
         (0x200/0x300/0x400/0x500 + node) carry 4 setpoints each, TPDO1 (0x180 + node) the \
         multiplexed zone status, 0x080 + node the emergency messages, 0x700 + node the \
         heartbeat, 0x000 the writer's NMT commands. {} zones, {} per node, node ids \
         {}..={}. Generated by filmcd dbc.\";",
        map.zones(),
        map.zones_per_node(),
        map.first_node_id(),
        map.node_ids().end - 1
    );
    for c in comments {
        let _ = writeln!(w, "{c}");
    }
    let _ = writeln!(w);
    for v in vals {
        let _ = writeln!(w, "{v}");
    }
    out
}

/// The line PLC's status message: speed and draw (0xFFFF: not available), the state bits, the
/// alive counter.
fn line_status(w: &mut String, plc: LinePlc, comments: &mut Vec<String>) {
    let cob = plc.cob_id();
    let _ = writeln!(w, "BO_ {cob} LineStatus_PLC: {LINE_STATUS_DLC} LinePLC");
    let na = f64::from(NOT_AVAILABLE);
    let _ = writeln!(
        w,
        " SG_ LineSpeed : 0|16@1+ (0.1,0) [0|{}] \"m/min\" Writer",
        na * 0.1
    );
    let _ = writeln!(
        w,
        " SG_ LineDraw : 16|16@1+ (0.001,0) [0|{}] \"\" Writer",
        na * 0.001
    );
    for (sig, bit) in [
        ("LineRunning", 32),
        ("SheetBreak", 33),
        ("GaugeOnSheet", 34),
    ] {
        let _ = writeln!(w, " SG_ {sig} : {bit}|1@1+ (1,0) [0|1] \"\" Writer");
    }
    let _ = writeln!(
        w,
        " SG_ LineAliveCounter : 40|8@1+ (1,0) [0|255] \"\" Writer\n"
    );
    comments.push(format!(
        "CM_ BO_ {cob} \"Line PLC status v{LINE_PLC_WIRE_VERSION} (TPDO1 of node {}): speed 0.1 m/min and draw 0.001 per bit, 65535 = not available; state bits; alive counter +1 per message; bits 35-39 and bytes 6-7 reserved\";",
        plc.node_id()
    ));
}
