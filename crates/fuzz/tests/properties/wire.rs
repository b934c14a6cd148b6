//! Gauge frames, the cannelloni stream, CAN frames, the die-bolt messages and their DBC.

use can_dbc::Dbc;
use filmcd_core::wire::can::{CanFrame, CanFrameError};
use filmcd_core::wire::cannelloni::{self, CannelloniError, FrameDecoder, MAX_ENCODED_LEN};
use filmcd_core::wire::dbc::dbc;
use filmcd_core::wire::diebolt::{
    DecodeError, DieBoltMessage, EMCY_COB_BASE, EmcyCode, EmcyTarget, Emergency, EncodeError,
    FaultBits, HEARTBEAT_COB_BASE, NMT_COB_ID, NmtState, RPDO_COB_BASE, TPDO1_COB_BASE, ZoneMap,
    ZoneStatus,
};
use filmcd_core::wire::gauge::{
    Direction, GaugeFrameError, GaugeSample, MAX_FRAME_LEN, MAX_SAMPLES_PER_FRAME, SampleFlags,
    decode_frame_info, encode_frame,
};
use proptest::collection::vec;
use proptest::prelude::*;

fn sample() -> impl Strategy<Value = GaugeSample> {
    (
        any::<u32>(),
        any::<bool>(),
        any::<u32>(),
        -1.0e5f32..1.0e5,
        any::<u64>(),
        0.0f32..1.0e4,
        0u8..8,
    )
        .prop_map(
            |(traverse, rev, seq, cd_mm, timestamp_us, value_um, flags)| GaugeSample {
                traverse,
                direction: if rev {
                    Direction::Reverse
                } else {
                    Direction::Forward
                },
                seq,
                cd_mm,
                timestamp_us,
                value_um,
                flags: SampleFlags::from_bits(flags).unwrap_or_default(),
            },
        )
}

fn encoded(seq: u32, samples: &[GaugeSample]) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode_frame(seq, samples, &mut buf).unwrap();
    buf[..n].to_vec()
}

/// Any classic frame: standard, extended or remote.
fn can_frame() -> impl Strategy<Value = CanFrame> {
    prop_oneof![
        (0u32..=0x7FF, vec(any::<u8>(), 0..=8))
            .prop_map(|(id, d)| CanFrame::new_standard(id, &d).unwrap()),
        (0u32..=0x1FFF_FFFF, vec(any::<u8>(), 0..=8))
            .prop_map(|(id, d)| CanFrame::new_extended(id, &d).unwrap()),
        (0u32..=0x7FF, any::<bool>(), 0u8..=8)
            .prop_map(|(id, ext, dlc)| { CanFrame::new_remote(id, ext, dlc).unwrap() }),
    ]
}

/// A valid zone map: zones, zones per node, and a first node id that leaves room for them.
fn zone_map(max_zones: usize) -> impl Strategy<Value = ZoneMap> {
    (1..=max_zones, 1usize..=16, any::<u8>()).prop_map(|(zones, per_node, k)| {
        // At most 127 nodes: more zones need more per node.
        let per_node = per_node.max(zones.div_ceil(127));
        let nodes = zones.div_ceil(per_node);
        let room = 127 - nodes + 1; // first ids 1..=room fit
        ZoneMap::new(zones, per_node, (usize::from(k) % room + 1) as u8).unwrap()
    })
}

fn decode_all(stream: &[u8], chunks: &[usize]) -> Vec<Result<CanFrame, CannelloniError>> {
    let mut d = FrameDecoder::new();
    let mut out = Vec::new();
    let mut rest = stream;
    let mut sizes = chunks.iter().copied().cycle();
    while !rest.is_empty() {
        let k = sizes.next().unwrap_or(rest.len()).clamp(1, rest.len());
        let (mut piece, tail) = rest.split_at(k);
        rest = tail;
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

proptest! {
    #![proptest_config(super::config(256))]

    #[test]
    fn gauge_frames_round_trip(seq in any::<u32>(), samples in vec(sample(), 0..=MAX_SAMPLES_PER_FRAME)) {
        let bytes = encoded(seq, &samples);
        let mut out = [GaugeSample::default(); MAX_SAMPLES_PER_FRAME];
        let info = decode_frame_info(&bytes, &mut out).unwrap();
        prop_assert_eq!(info.frame_seq, seq);
        prop_assert_eq!(&out[..info.count], &samples[..]);
    }

    #[test]
    fn any_corrupted_bit_of_a_gauge_frame_is_refused(
        samples in vec(sample(), 0..=8), bit in any::<prop::sample::Index>()
    ) {
        let mut bytes = encoded(7, &samples);
        let i = bit.index(bytes.len() * 8);
        bytes[i / 8] ^= 1 << (i % 8);
        let mut out = [GaugeSample::default(); MAX_SAMPLES_PER_FRAME];
        prop_assert!(decode_frame_info(&bytes, &mut out).is_err());
    }

    #[test]
    fn a_cut_or_padded_gauge_frame_is_a_length_error(
        samples in vec(sample(), 1..=8), cut in any::<prop::sample::Index>(), pad in 1usize..8
    ) {
        let bytes = encoded(1, &samples);
        let mut out = [GaugeSample::default(); MAX_SAMPLES_PER_FRAME];
        let short = &bytes[..cut.index(bytes.len())];
        let is_truncated = matches!(
            decode_frame_info(short, &mut out),
            Err(GaugeFrameError::Truncated { .. })
        );
        prop_assert!(is_truncated);
        let mut long = bytes.clone();
        long.extend(std::iter::repeat_n(0, pad));
        let is_mismatch = matches!(
            decode_frame_info(&long, &mut out),
            Err(GaugeFrameError::LengthMismatch { .. })
        );
        prop_assert!(is_mismatch);
    }

    #[test]
    fn arbitrary_bytes_are_a_gauge_frame_or_a_typed_error(data in vec(any::<u8>(), 0..1600)) {
        let mut out = [GaugeSample::default(); MAX_SAMPLES_PER_FRAME];
        let _ = decode_frame_info(&data, &mut out);
        filmcd_fuzz::fuzz_gauge_frame(&data);
    }

    #[test]
    fn cannelloni_frames_round_trip_however_the_stream_is_split(
        frames in vec(can_frame(), 0..20), chunks in vec(1usize..16, 1..8)
    ) {
        let mut stream = Vec::new();
        for f in &frames {
            let mut buf = [0u8; MAX_ENCODED_LEN];
            let n = cannelloni::encode_frame(f, &mut buf);
            stream.extend_from_slice(&buf[..n]);
        }
        let want: Vec<_> = frames.iter().copied().map(Ok).collect();
        prop_assert_eq!(decode_all(&stream, &chunks), want);
    }

    #[test]
    fn any_cannelloni_stream_decodes_the_same_however_it_is_split(
        stream in vec(any::<u8>(), 0..400), chunks in vec(1usize..32, 1..8)
    ) {
        let whole = decode_all(&stream, &[stream.len().max(1)]);
        prop_assert_eq!(decode_all(&stream, &chunks), whole.clone());
        // Only the documented errors, and the stream stops at the first fatal one.
        for (i, r) in whole.iter().enumerate() {
            if let Err(e) = r {
                prop_assert!(!e.is_fatal() || i == whole.len() - 1);
            }
        }
    }

    #[test]
    fn a_can_frame_from_a_raw_word_is_valid_or_a_typed_error(
        word in any::<u32>(), len in 0u8..16, payload in vec(any::<u8>(), 0..16)
    ) {
        match CanFrame::from_id_word(word, len, &payload) {
            Ok(f) => {
                prop_assert!(f.len() <= 8);
                prop_assert!(f.is_remote() || f.data() == &payload[..]);
                let again = CanFrame::from_id_word(f.id_word(), f.len(), f.data());
                prop_assert_eq!(again, Ok(f));
            }
            Err(CanFrameError::PayloadTooLong(_)) => prop_assert!(len > 8 || payload.len() > 8),
            Err(CanFrameError::LengthMismatch { .. }) => {
                prop_assert!(payload.len() != usize::from(len));
            }
            Err(e) => return Err(TestCaseError::fail(format!("unexpected {e:?}"))),
        }
    }

    #[test]
    fn any_frame_on_any_zone_map_decodes_or_is_a_typed_error(map in zone_map(300), f in can_frame()) {
        match map.decode(&f) {
            Err(DecodeError::Foreign(w)) => prop_assert_eq!(w, f.id_word()),
            Err(_) => {
                // Only frames of this map's nodes are judged malformed.
                let node = (f.id() & 0x7F) as u8;
                prop_assert!(map.node_ids().contains(&node) && !f.is_extended());
            }
            Ok(_) => prop_assert!(!f.is_extended() && !f.is_remote()),
        }
        let mut data = vec![(map.zones() % 256) as u8, (map.zones() / 256) as u8];
        data.extend([map.zones_per_node() as u8, map.first_node_id()]);
        data.extend(f.id_word().to_le_bytes());
        data.push(f.len());
        data.extend(f.data());
        filmcd_fuzz::fuzz_can_frame(&data);
    }

    #[test]
    fn setpoints_round_trip_at_their_resolution(map in zone_map(300), seed in vec(0u32..=10_000, 300)) {
        let pct: Vec<f64> = seed[..map.zones()].iter().map(|&r| f64::from(r) / 100.0 + 0.004).map(|v| v.min(100.0)).collect();
        let mut frames = vec![CanFrame::new_standard(0, &[]).unwrap(); map.setpoint_frame_count()];
        let n = map.encode_setpoints(&pct, &mut frames).unwrap();
        prop_assert_eq!(n, map.setpoint_frame_count());
        let mut got = vec![f64::NAN; map.zones()];
        for f in &frames[..n] {
            let Ok(DieBoltMessage::Setpoints { first_zone, count, pct }) = map.decode(f) else {
                return Err(TestCaseError::fail("not a setpoint frame"));
            };
            got[first_zone..first_zone + count].copy_from_slice(&pct[..count]);
        }
        for (a, b) in pct.iter().zip(&got) {
            prop_assert!((a - b).abs() <= 0.005 + 1e-9, "{a} vs {b}");
        }
    }

    #[test]
    fn no_setpoint_outside_0_to_100_or_non_finite_is_encoded(
        map in zone_map(64), zone in any::<prop::sample::Index>(),
        bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), 100.0001f64..1e300, -1e300f64..-0.0001]
    ) {
        let mut pct = vec![50.0; map.zones()];
        let z = zone.index(map.zones());
        pct[z] = bad;
        let mut frames = vec![CanFrame::new_standard(0, &[]).unwrap(); map.setpoint_frame_count()];
        let is_refused = matches!(
            map.encode_setpoints(&pct, &mut frames),
            Err(EncodeError::OutOfRange { zone, .. }) if zone == z
        );
        prop_assert!(is_refused);
    }

    #[test]
    fn status_heartbeat_and_emergency_round_trip(
        map in zone_map(300), zone in any::<prop::sample::Index>(),
        applied in 0u16..=10_000, output in 0u16..=10_000, faults in any::<u8>(),
        state in prop::sample::select(vec![NmtState::BootUp, NmtState::Stopped, NmtState::Operational, NmtState::PreOperational]),
        code in any::<u16>(), register in any::<u8>(), whole_node in any::<bool>()
    ) {
        let z = zone.index(map.zones());
        let node = map.node_of_zone(z).unwrap();
        let s = ZoneStatus { zone: z, applied_pct: f64::from(applied) / 100.0, output_pct: f64::from(output) / 100.0, faults: FaultBits(faults) };
        prop_assert_eq!(map.decode(&map.encode_status(&s).unwrap()), Ok(DieBoltMessage::Status(s)));
        let hb = map.encode_heartbeat(node, state).unwrap();
        prop_assert_eq!(map.decode(&hb), Ok(DieBoltMessage::Heartbeat { node, state }));
        let e = Emergency {
            node,
            code: EmcyCode(code),
            register,
            target: if whole_node { EmcyTarget::Node } else { EmcyTarget::Zone(z) },
        };
        prop_assert_eq!(map.decode(&map.encode_emcy(&e).unwrap()), Ok(DieBoltMessage::Emergency(e)));
    }
}

/// The message ids the DBC of `map` must list: NMT, then per node its RPDOs, TPDO1, EMCY and
/// heartbeat.
fn expected_ids(map: &ZoneMap) -> Vec<u32> {
    let mut want = vec![NMT_COB_ID];
    for node in map.node_ids() {
        let n = u32::from(node);
        let rpdos = map.zones_of_node(node).len().div_ceil(4);
        want.extend(RPDO_COB_BASE[..rpdos].iter().map(|b| b + n));
        want.extend([
            TPDO1_COB_BASE + n,
            EMCY_COB_BASE + n,
            HEARTBEAT_COB_BASE + n,
        ]);
    }
    want.sort_unstable();
    want
}

proptest! {
    // Parsing a DBC is the slow part: fewer cases, smaller lines.
    #![proptest_config(super::config(48))]

    #[test]
    fn the_dbc_of_any_zone_map_parses_and_lists_exactly_its_messages(map in zone_map(40)) {
        let text = dbc(&map);
        let parsed = Dbc::try_from(text.as_str()).map_err(|e| TestCaseError::fail(format!("{e:?}")))?;
        let mut have: Vec<u32> = parsed.messages.iter().map(|m| m.id.raw()).collect();
        have.sort_unstable();
        prop_assert_eq!(have, expected_ids(&map));
        // Every signal fits its message and every setpoint signal is 16 bits at 0.01 %.
        for m in &parsed.messages {
            for s in &m.signals {
                prop_assert!(s.start_bit + s.size <= 8 * m.size, "{} in {}", s.name, m.name);
                if s.name.ends_with("_Setpoint") {
                    prop_assert_eq!((s.size, s.factor), (16, 0.01));
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(super::config(256))]

    /// The line PLC's status message: every payload of the right length decodes or is refused
    /// as reserved; what decodes re-encodes to the same bytes; every encodable status round
    /// trips at the wire's resolution.
    #[test]
    fn line_plc_status_decodes_or_refuses_and_round_trips(
        node in 1u8..=127,
        data in vec(any::<u8>(), 0..=8),
        speed in proptest::option::of(0.0f64..6553.0),
        draw in proptest::option::of(0.0f64..65.0),
        bits in 0u8..8,
        counter in any::<u8>(),
    ) {
        use filmcd_core::wire::line_plc::{LinePlc, LineStatus, LineStatusError};
        let plc = LinePlc::new(node).unwrap();
        let f = CanFrame::new_standard(plc.cob_id(), &data).unwrap();
        match plc.decode(&f) {
            Ok(s) => prop_assert_eq!(plc.encode(&s), Ok(f)),
            Err(LineStatusError::BadLength { got, .. }) => prop_assert_ne!(got, 8),
            Err(LineStatusError::ReservedBits { .. }) => {
                prop_assert!(data[4] & 0xF8 != 0 || data[6] != 0 || data[7] != 0)
            }
            Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
        }
        let s = LineStatus {
            speed_m_min: speed,
            draw,
            running: bits & 1 != 0,
            sheet_break: bits & 2 != 0,
            gauge_on_sheet: bits & 4 != 0,
            counter,
        };
        let back = plc.decode(&plc.encode(&s).unwrap()).unwrap();
        prop_assert_eq!((back.running, back.sheet_break, back.gauge_on_sheet, back.counter), (s.running, s.sheet_break, s.gauge_on_sheet, s.counter));
        let close = |a: Option<f64>, b: Option<f64>, tol: f64| match (a, b) {
            (Some(a), Some(b)) => (a - b).abs() <= tol,
            (None, None) => true,
            _ => false,
        };
        prop_assert!(close(back.speed_m_min, speed, 0.0501));
        prop_assert!(close(back.draw, draw, 0.000501));
    }
}
