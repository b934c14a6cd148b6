//! The seed inputs of every fuzz target, written into `fuzz/corpus/<target>/seed-*`: valid
//! encodings from the encoders, the shipped files, and small edge cases. The seeds are
//! committed; rerun after a format changes:
//!
//!     cargo test -p filmcd-fuzz --test corpus -- --ignored write_seeds

use std::path::Path;

use filmcd_core::control::{ControlModel, ControllerKind};
use filmcd_core::model::{IdentMeta, IdentifiedModel, ModalModel, ModeSelection};
use filmcd_core::wire::can::CanFrame;
use filmcd_core::wire::cannelloni::{self, HANDSHAKE, MAX_ENCODED_LEN};
use filmcd_core::wire::diebolt::{
    EmcyCode, EmcyTarget, Emergency, FaultBits, NmtCommand, NmtState, ZoneMap, ZoneStatus,
};
use filmcd_core::wire::gauge::{Direction, GaugeSample, MAX_FRAME_LEN, SampleFlags, encode_frame};
use filmcd_core::zone::ZoneMode;
use filmcd_fuzz::corpus_dir;

fn write(target: &str, name: &str, data: &[u8]) {
    let dir = corpus_dir(target);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(format!("seed-{name}")), data).unwrap();
}

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn gauge() {
    let sample = |i: u32, direction| GaugeSample {
        traverse: 7,
        direction,
        seq: i,
        cd_mm: 12.5 * i as f32,
        timestamp_us: 1_000 * u64::from(i),
        value_um: 79.0 + i as f32 * 0.01,
        flags: if i == 51 {
            SampleFlags::END_OF_TRAVERSE
        } else {
            SampleFlags::NONE
        },
    };
    let mut buf = [0u8; MAX_FRAME_LEN];
    for (name, count, dir) in [
        ("empty", 0, Direction::Forward),
        ("one", 1, Direction::Reverse),
        ("full", 52, Direction::Forward),
    ] {
        let samples: Vec<_> = (0..count).map(|i| sample(i, dir)).collect();
        let n = encode_frame(count, &samples, &mut buf).unwrap();
        write("gauge_frame", name, &buf[..n]);
    }
    let flagged = [GaugeSample {
        flags: SampleFlags::NO_SHEET.with(SampleFlags::GAUGE_FAULT),
        ..sample(3, Direction::Forward)
    }];
    let n = encode_frame(u32::MAX, &flagged, &mut buf).unwrap();
    write("gauge_frame", "flags", &buf[..n]);
}

/// Frames of every die-bolt message of the shipped line (49 zones, 8 per node, from node 1).
fn diebolt_frames() -> Vec<(&'static str, CanFrame)> {
    let map = ZoneMap::new(49, 8, 1).unwrap();
    let mut rpdo = vec![CanFrame::new_standard(0, &[]).unwrap(); map.setpoint_frame_count()];
    let pct: Vec<f64> = (0..49).map(|z| z as f64 * 2.0).collect();
    let n = map.encode_setpoints(&pct, &mut rpdo).unwrap();
    let status = ZoneStatus {
        zone: 12,
        applied_pct: 42.0,
        output_pct: 41.5,
        faults: FaultBits(FaultBits::OVER_TEMPERATURE),
    };
    let emcy = Emergency {
        node: 2,
        code: EmcyCode::OVER_TEMPERATURE,
        register: 0x09,
        target: EmcyTarget::Zone(11),
    };
    vec![
        ("rpdo1", rpdo[0]),
        ("rpdo-last", rpdo[n - 1]),
        ("status", map.encode_status(&status).unwrap()),
        (
            "heartbeat",
            map.encode_heartbeat(3, NmtState::PreOperational).unwrap(),
        ),
        ("emcy", map.encode_emcy(&emcy).unwrap()),
        (
            "emcy-reset-node",
            map.encode_emcy(&Emergency {
                code: EmcyCode::ERROR_RESET,
                register: 0,
                target: EmcyTarget::Node,
                ..emcy
            })
            .unwrap(),
        ),
        ("nmt", map.encode_nmt(NmtCommand::Start, 7).unwrap()),
        ("remote", CanFrame::new_remote(0x701, false, 1).unwrap()),
        (
            "extended",
            CanFrame::new_extended(0x18FF_0001, &[1, 2, 3]).unwrap(),
        ),
    ]
}

fn can() {
    for (name, f) in diebolt_frames() {
        let mut data = vec![49, 0, 8, 1];
        data.extend_from_slice(&f.id_word().to_le_bytes());
        data.push(f.len());
        data.extend_from_slice(f.data());
        write("can_frame", name, &data);
    }
}

fn cannelloni() {
    let mut stream = vec![5u8];
    stream.extend_from_slice(HANDSHAKE);
    for (_, f) in diebolt_frames() {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let n = cannelloni::encode_frame(&f, &mut buf);
        stream.extend_from_slice(&buf[..n]);
    }
    write("cannelloni_stream", "frames", &stream);
    // A CAN FD frame (skipped whole), then a classic one.
    let mut fd = vec![1u8];
    fd.extend_from_slice(HANDSHAKE);
    fd.extend_from_slice(&[0, 0, 1, 0x23, 0x80 | 12, 0]);
    fd.extend_from_slice(&[0xAB; 12]);
    fd.extend_from_slice(&[0, 0, 7, 1, 1, 5]);
    write("cannelloni_stream", "fd-then-classic", &fd);
}

fn requests() {
    let lines = [
        ("status", r#"{"cmd":"status","id":1}"#),
        ("zones", r#"{"cmd":"zones"}"#),
        (
            "set-zone-mode",
            r#"{"cmd":"set-zone-mode","zones":"3-9,12","mode":"manual","id":"a"}"#,
        ),
        (
            "set-zone-setpoint",
            r#"{"cmd":"set-zone-setpoint","zones":[1,2,49],"setpoint_pct":42.5}"#,
        ),
        (
            "set-controller",
            r#"{"cmd":"set-controller","controller":"imc"}"#,
        ),
        (
            "ack-alarm",
            r#"{"cmd":"ack-alarm","alarm":"heater-emcy","zone":12}"#,
        ),
        (
            "shelve-alarm",
            r#"{"cmd":"shelve-alarm","alarm":"zone-unavailable","zone":7,"minutes":30}"#,
        ),
        ("history", r#"{"cmd":"history","from":"-2h","limit":10}"#),
        (
            "nan",
            r#"{"cmd":"set-zone-setpoint","zones":1,"setpoint_pct":NaN}"#,
        ),
    ];
    for (name, l) in lines {
        write("control_request", name, l.as_bytes());
    }
}

fn files() {
    let rc = repo().join("runtime-config");
    let read = |p: &str| std::fs::read(rc.join(p)).unwrap();
    write("line_toml", "shipped", &read("line.toml"));
    write("control_model_file", "fp-sc1", &read("model-fp-sc1.toml"));
    for e in std::fs::read_dir(rc.join("scenarios")).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_stem().unwrap().to_string_lossy().into_owned();
        write("scenario_file", &name, &std::fs::read(&p).unwrap());
    }
    let m = ControlModel {
        zones: 6,
        lanes: 24,
        kp: 0.15,
        sigma2: 3.0,
        lanes_per_zone: 4.0,
        centre_offset: 1.5,
        alpha: 0.6,
        delay: 1,
        zone_centres: None,
    };
    let modal = ModalModel::realise(&m, ModeSelection::Count(4)).unwrap();
    let model = modal.to_full().unwrap();
    let meta = IdentMeta {
        method: "cd-modal".into(),
        block_rows: 4,
        order: model.states(),
        order_rule: "fixed".into(),
        singular_values: vec![],
        feedthrough: false,
        spectral_radius_estimated: 0.6,
        spectral_radius: 0.6,
        stability_enforced: None,
        fit_percent: vec![99.0; model.outputs()],
        data_hash: "0".into(),
        estimation_samples: 1,
        validation_samples: 1,
    };
    let id = IdentifiedModel {
        meta,
        model,
        modal: Some(modal),
    };
    let text = toml::to_string(&id.to_file()).unwrap();
    write("state_space_file", "modal-6x24", text.as_bytes());
    write(
        "fdd_design_file",
        "lanes-2x1",
        br#"version = 1
model_hash = "0123456789abcdef"
window = 1
lanes = 2
zones = 1
coordinates = "lanes"
output_offset = [0.0, 0.0]
input_offset = [50.0]

[[generators]]
target = "gauge"
p = [1.0, 0.0, -1.0, 0.0]
h = [0.5, 0.0]
j1 = 1.0
j2 = 0.1
eps1 = 0.0
eps2 = 1.0
delta = 0.0
centre = 0.0
limit = 1.0

[[generators]]
target = "bolt"
zone = 0
p = [0.0, 1.0, 0.0, -1.0]
h = [0.0, 0.5]
j1 = 1.0
j2 = 0.1
eps1 = 0.0
eps2 = 1.0
delta = 0.0
"#,
    );
    let state = filmcd::persist::PersistedState {
        format: filmcd::persist::FORMAT,
        line_id: "line-1".into(),
        zone_modes: vec![ZoneMode::Auto, ZoneMode::Manual, ZoneMode::Auto],
        manual_pct: vec![0.0, 42.5, 0.0],
        controller: ControllerKind::Imc,
        sent_pct: vec![50.0, 42.5, 100.0],
        unacknowledged_alarms: vec![filmcd::persist::PersistedAlarm {
            name: "heater-emcy".into(),
            zone: Some(2),
            first_raised_cycle: 52,
            first_raised_unix_ms: 1_797_197_943_756,
        }],
        shelved_alarms: vec![filmcd::persist::PersistedShelve {
            name: "zone-unavailable".into(),
            zone: Some(3),
            until_unix_ms: 1_797_199_943_756,
        }],
        recipe: None,
    };
    write(
        "state_file",
        "three-zones",
        &serde_json::to_vec_pretty(&state).unwrap(),
    );
}

#[test]
#[ignore = "writes the committed seeds: run by hand after a format changes"]
fn write_seeds() {
    gauge();
    can();
    cannelloni();
    requests();
    files();
    println!("seeds written under {}", corpus_dir("").display());
}
