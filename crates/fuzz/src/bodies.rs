//! The bodies. Each takes any bytes; what it asserts beyond "no panic" is in its doc comment.

use std::path::Path;

use filmcd::config::{RuntimeConfig, parse_control_model, parse_design, parse_state_space};
use filmcd::control_socket::protocol::{self, ErrorCode, ZoneSpec};
use filmcd::persist;
use filmcd_core::wire::can::CanFrame;
use filmcd_core::wire::cannelloni::{self, FrameDecoder, HandshakeCheck, MAX_ENCODED_LEN};
use filmcd_core::wire::diebolt::{DieBoltMessage, EmcyTarget, ZoneMap};
use filmcd_core::wire::gauge::{
    GaugeSample, MAX_FRAME_LEN, MAX_SAMPLES_PER_FRAME, decode_frame_info, encode_frame,
};
use filmcd_core::wire::line_plc::LinePlc;
use filmcd_plant::scenario::Scenario;

/// A gauge datagram. What the decoder accepts, the encoder writes back byte for byte (so no
/// field is read loosely); too small an output is its typed error, not a partial write.
pub fn fuzz_gauge_frame(data: &[u8]) {
    let mut out = [GaugeSample::default(); MAX_SAMPLES_PER_FRAME];
    let Ok(info) = decode_frame_info(data, &mut out) else {
        return;
    };
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode_frame(info.frame_seq, &out[..info.count], &mut buf)
        .expect("a decoded frame re-encodes");
    assert_eq!(&buf[..n], data, "decoded frame re-encodes to other bytes");
    if info.count > 0 {
        let mut small = vec![GaugeSample::default(); info.count - 1];
        assert!(decode_frame_info(data, &mut small).is_err());
    }
}

/// Decodes `stream` read in chunks of `chunk` bytes: every frame and error up to the first
/// fatal error.
fn decode_stream(
    stream: &[u8],
    chunk: usize,
) -> Vec<Result<CanFrame, cannelloni::CannelloniError>> {
    let mut d = FrameDecoder::new();
    let mut out = Vec::new();
    for mut piece in stream.chunks(chunk.max(1)) {
        loop {
            match d.next_frame(&mut piece) {
                Ok(Some(f)) => out.push(Ok(f)),
                Ok(None) => break,
                Err(e) => {
                    out.push(Err(e));
                    if e.is_fatal() {
                        return out;
                    }
                }
            }
        }
    }
    out
}

/// The cannelloni byte stream: byte 0 is a read size (1..=32), then a handshake of 12 bytes
/// (checked in reads of that size), then frames. The frames and errors do not depend on how
/// the stream is split into reads; a decoded frame re-encodes to a stream that decodes to it.
pub fn fuzz_cannelloni_stream(data: &[u8]) {
    let Some((&k, rest)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(k % 32) + 1;
    let (hello, stream) = rest.split_at(rest.len().min(12));
    let mut hs = HandshakeCheck::new();
    for piece in hello.chunks(chunk) {
        match hs.feed(piece) {
            Ok(n) => assert_eq!(n, piece.len()),
            Err(e) => assert!(e.is_fatal()),
        }
    }
    let whole = decode_stream(stream, stream.len());
    assert_eq!(
        decode_stream(stream, chunk),
        whole,
        "depends on the read size"
    );
    for f in whole.iter().filter_map(|r| r.as_ref().ok()) {
        let mut buf = [0u8; MAX_ENCODED_LEN];
        let n = cannelloni::encode_frame(f, &mut buf);
        assert_eq!(decode_stream(&buf[..n], n), [Ok(*f)]);
    }
}

/// A CAN frame for a zone map, both from the bytes: zones (2 bytes), zones per node, first
/// node id, then the Linux `can_id` word (4 bytes, little-endian), the length and the payload.
/// Decoding never panics; a die-bolt message it decodes re-encodes to the same frame (the
/// bytes the layout reserves or leaves unused excepted), and so does a line PLC status message.
pub fn fuzz_can_frame(data: &[u8]) {
    let Some((head, payload)) = data.split_first_chunk::<9>() else {
        return;
    };
    let zones = usize::from(u16::from_le_bytes([head[0], head[1]]) % 2100);
    let Ok(map) = ZoneMap::new(zones, usize::from(head[2] % 17), head[3]) else {
        return;
    };
    let word = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
    let Ok(frame) = CanFrame::from_id_word(word, head[8] % 10, payload) else {
        return;
    };
    assert!(frame.data().len() <= 8);
    // The same frame as the line PLC's status message, for a PLC at a node id from the bytes.
    if let Ok(plc) = LinePlc::new(head[3] % 127 + 1)
        && plc.is_status(&frame)
        && let Ok(s) = plc.decode(&frame)
    {
        assert_eq!(plc.encode(&s), Ok(frame), "line status");
    }
    match map.decode(&frame) {
        Ok(DieBoltMessage::Status(s)) => {
            assert_eq!(map.encode_status(&s), Ok(frame), "status");
        }
        Ok(DieBoltMessage::Heartbeat { node, state }) => {
            assert_eq!(map.encode_heartbeat(node, state), Ok(frame), "heartbeat");
        }
        Ok(DieBoltMessage::Emergency(e)) => {
            if let EmcyTarget::Zone(z) = e.target {
                assert_eq!(map.node_of_zone(z), Some(e.node));
            }
            let again = map.encode_emcy(&e).expect("a decoded emergency re-encodes");
            assert_eq!(
                (again.id(), &again.data()[..4]),
                (frame.id(), &frame.data()[..4])
            );
        }
        Ok(DieBoltMessage::Setpoints {
            first_zone,
            count,
            pct,
        }) => {
            let mut all = vec![0.0; map.zones()];
            all[first_zone..first_zone + count].copy_from_slice(&pct[..count]);
            let mut frames = vec![frame; map.setpoint_frame_count()];
            let n = map.encode_setpoints(&all, &mut frames).expect("in range");
            let again = frames[..n]
                .iter()
                .find(|f| f.id() == frame.id())
                .expect("its RPDO");
            assert_eq!(&again.data()[..2 * count], &frame.data()[..2 * count]);
        }
        Err(_) => {}
    }
}

/// The request-parse codes of docs/control-socket.md: nothing else comes out of parsing.
const PARSE_CODES: [ErrorCode; 4] = [
    ErrorCode::MalformedJson,
    ErrorCode::BadRequest,
    ErrorCode::UnknownCommand,
    ErrorCode::BadArgument,
];

/// One control-socket request line. Parsing fails only with a request-parse code; a zone set
/// folds into ranges within the line, bounded whatever it asks; the answer lines are JSON
/// carrying the request's id.
pub fn fuzz_control_request(data: &[u8]) {
    let (id, request) = protocol::parse(data);
    if let Err(e) = &request {
        assert!(PARSE_CODES.contains(&e.code), "{e:?}");
    }
    let zones: Option<ZoneSpec> = serde_json::from_slice::<serde_json::Value>(data)
        .ok()
        .and_then(|v| v.get("zones").cloned())
        .and_then(|z| serde_json::from_value(z).ok());
    if let Some(spec) = zones
        && let Ok(ranges) = spec.ranges(49)
    {
        assert!(ranges.iter().all(|r| r.first <= r.last && r.last < 49));
        assert!(ranges.windows(2).all(|w| w[0].last + 1 < w[1].first));
    }
    let line = match request {
        Ok(_) => protocol::ok_line(id.clone(), serde_json::Value::Null),
        Err(e) => protocol::error_line(id.clone(), &e),
    };
    let back: serde_json::Value = serde_json::from_str(&line).expect("answers are JSON");
    assert_eq!(back.get("id"), id.as_ref());
    assert!(line.ends_with('\n') && !line[..line.len() - 1].contains('\n'));
}

fn text(data: &[u8]) -> String {
    String::from_utf8_lossy(data).into_owned()
}

/// `line.toml`: parsed and validated, or refused by an error naming this file (or the model or
/// design file it names).
pub fn fuzz_line_toml(data: &[u8]) {
    let path = Path::new("fuzz/line.toml");
    let text = text(data);
    // A line naming a model or design file would read whatever file it names (/dev/zero
    // never ends): those files have targets of their own.
    if text.contains("model_file") || text.contains("design_file") {
        return;
    }
    if let Err(e) = RuntimeConfig::from_toml(path, &text) {
        assert!(!e.file.as_os_str().is_empty(), "{e}");
        assert!(!e.reason.is_empty(), "{e}");
    }
}

/// The controllers' model file (`filmcd ident bump --out`).
pub fn fuzz_control_model_file(data: &[u8]) {
    let path = Path::new("fuzz/model.toml");
    if let Err(e) = parse_control_model(path, &text(data)) {
        assert_eq!(e.file, path, "{e}");
    }
}

/// A state-space model file (`filmcd ident n4sid --out`): what loads is a validated model.
pub fn fuzz_state_space_file(data: &[u8]) {
    let path = Path::new("fuzz/model.toml");
    match parse_state_space(path, &text(data)) {
        Err(e) => assert_eq!(e.file, path, "{e}"),
        Ok(m) => {
            let again = toml_text(&m.to_file());
            assert!(
                parse_state_space(path, &again).is_ok(),
                "re-written model refused"
            );
        }
    }
}

fn toml_text(v: &filmcd_core::model::StateSpaceFile) -> String {
    toml::to_string(v).expect("serialises")
}

/// A fault-monitor design file (`filmcd fdd design --out`).
pub fn fuzz_fdd_design_file(data: &[u8]) {
    let path = Path::new("fuzz/line.fdd.toml");
    if let Err(e) = parse_design(path, &text(data)) {
        assert_eq!(e.file, path, "{e}");
    }
}

/// The operator-state file: a state this runtime would apply, or `Corrupt`; what it takes
/// written back is taken again.
pub fn fuzz_state_file(data: &[u8]) {
    let path = Path::new("fuzz/state.json");
    match persist::parse(path, data) {
        Err(persist::PersistError::Corrupt { file, .. }) => assert_eq!(file, path),
        Err(e) => panic!("parsing bytes can only find them corrupt: {e}"),
        Ok(s) => {
            assert!(s.check().is_ok());
            let again = serde_json::to_vec(&s).expect("serialises");
            assert!(
                persist::parse(path, &again).is_ok(),
                "re-written state refused"
            );
        }
    }
}

/// A plant scenario file: validated, or refused naming the file; a validated one answers at
/// any time.
pub fn fuzz_scenario_file(data: &[u8]) {
    match Scenario::parse(&text(data), "fuzz.toml") {
        Err(e) => assert!(e.to_string().contains("fuzz.toml"), "{e}"),
        Ok(s) => {
            for t in [0.0, 1.0, 1e3, 1e9, f64::NAN, f64::INFINITY] {
                let _ = s.active_at(t);
            }
        }
    }
}
