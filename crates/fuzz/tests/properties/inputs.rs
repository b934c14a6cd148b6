//! Control-socket requests (JSON), `line.toml`, the model files and the operator-state file.

use std::path::Path;

use filmcd::config::{RuntimeConfig, parse_state_space};
use filmcd::control_socket::protocol::{self, ErrorCode, ZoneSpec, parse_text};
use filmcd::persist::{self, PersistError, PersistedState};
use filmcd_core::control::{ControlModel, ControllerKind};
use filmcd_core::model::{IdentMeta, IdentifiedModel, ModalModel, ModeSelection};
use filmcd_core::zone::ZoneMode;
use proptest::collection::vec;
use proptest::prelude::*;
use serde_json::{Value, json};

const COMMANDS: &[&str] = &[
    "status",
    "stats",
    "zones",
    "hold",
    "resume",
    "alarms",
    "profile",
    "fdd",
    "subscribe",
    "set-zone-mode",
    "set-zone-setpoint",
    "set-controller",
    "ack-alarm",
    "shelve-alarm",
    "unshelve-alarm",
    "history",
    "reboot",
];

/// JSON values of every kind, a few levels deep.
fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(|i| json!(i)),
        any::<u64>().prop_map(|u| json!(u)),
        (-1e300f64..1e300).prop_map(|f| json!(f)),
        "[ -~]{0,12}".prop_map(Value::String),
        prop::sample::select(vec![
            "manual",
            "auto",
            "imc",
            "industrial",
            "3-9",
            "1,4-6",
            "-2h",
            "now",
            "all"
        ])
        .prop_map(|s| json!(s)),
    ];
    leaf.prop_recursive(3, 24, 6, |inner| {
        prop_oneof![
            vec(inner.clone(), 0..6).prop_map(Value::Array),
            prop::collection::btree_map("[a-z_]{1,14}", inner, 0..5)
                .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

const PARSE_CODES: [ErrorCode; 4] = [
    ErrorCode::MalformedJson,
    ErrorCode::BadRequest,
    ErrorCode::UnknownCommand,
    ErrorCode::BadArgument,
];

fn zone_spans() -> impl Strategy<Value = Vec<(u64, u64)>> {
    vec((1u64..=60, 0u64..5).prop_map(|(a, w)| (a, a + w)), 1..8)
}

/// A valid operator state of 1..=12 zones with values on the 0.01 % grid (exact in JSON).
fn state() -> impl Strategy<Value = PersistedState> {
    (1usize..=12).prop_flat_map(|n| {
        (
            vec(any::<bool>(), n),
            vec(0u32..=10_000, n),
            vec(0u32..=10_000, n),
            any::<bool>(),
            "[A-Za-z0-9_-]{1,32}",
        )
            .prop_map(|(manual, m, s, imc, line_id)| PersistedState {
                format: persist::FORMAT,
                line_id,
                zone_modes: manual
                    .iter()
                    .map(|&b| if b { ZoneMode::Manual } else { ZoneMode::Auto })
                    .collect(),
                manual_pct: m.iter().map(|&r| f64::from(r) / 100.0).collect(),
                controller: if imc {
                    ControllerKind::Imc
                } else {
                    ControllerKind::Industrial
                },
                sent_pct: s.iter().map(|&r| f64::from(r) / 100.0).collect(),
                unacknowledged_alarms: vec![],
                shelved_alarms: vec![],
                recipe: imc.then(|| "edges-thin".into()),
            })
    })
}

fn shipped_line_toml() -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../runtime-config/line.toml");
    std::fs::read_to_string(p).unwrap()
}

/// TOML values a hand-edited file may carry in the wrong place.
fn toml_value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("-1".to_string()),
        Just("0".to_string()),
        Just("1e308".to_string()),
        Just("nan".to_string()),
        Just("-inf".to_string()),
        Just("9223372036854775807".to_string()),
        Just("true".to_string()),
        Just("\"x\"".to_string()),
        Just("[]".to_string()),
        Just("[1, \"a\"]".to_string()),
        Just("{ a = 1 }".to_string()),
        any::<i32>().prop_map(|i| i.to_string()),
        (-1e6f64..1e6).prop_map(|f| format!("{f:?}")),
    ]
}

proptest! {
    #![proptest_config(super::config(256))]

    #[test]
    fn any_request_line_parses_or_is_refused_with_a_request_code(data in vec(any::<u8>(), 0..300)) {
        if let (_, Err(e)) = protocol::parse(&data) {
            prop_assert!(PARSE_CODES.contains(&e.code), "{e:?}");
        }
        filmcd_fuzz::fuzz_control_request(&data);
    }

    #[test]
    fn any_request_object_parses_or_is_refused_with_a_request_code(
        cmd in prop::sample::select(COMMANDS), args in prop::collection::btree_map(
            prop::sample::select(vec!["zones", "mode", "setpoint_pct", "controller", "alarm", "zone", "minutes", "from", "to", "what", "limit", "id", "x"]),
            json_value(), 0..4)
    ) {
        let mut obj: serde_json::Map<String, Value> = args.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        obj.insert("cmd".into(), json!(cmd));
        let line = serde_json::to_vec(&Value::Object(obj.clone())).unwrap();
        let (id, r) = protocol::parse(&line);
        prop_assert_eq!(id.as_ref(), obj.get("id"));
        match r {
            Err(e) => prop_assert!(PARSE_CODES.contains(&e.code), "{e:?}"),
            Ok(_) => prop_assert!(cmd != "reboot"),
        }
        filmcd_fuzz::fuzz_control_request(&line);
    }

    #[test]
    fn answer_lines_are_one_json_line_carrying_the_id(id in proptest::option::of(json_value()), result in json_value()) {
        let line = protocol::ok_line(id.clone(), result.clone());
        prop_assert!(line.ends_with('\n') && line.matches('\n').count() == 1);
        let back: Value = serde_json::from_str(&line).unwrap();
        prop_assert_eq!(back.get("id"), id.as_ref());
        prop_assert_eq!(&back["result"], &result);
        let e = protocol::ProtoError::new(ErrorCode::OutOfRange, "zones: zone 60 is outside 1–49");
        let back: Value = serde_json::from_str(&protocol::error_line(id.clone(), &e)).unwrap();
        prop_assert_eq!(&back["error"]["code"], "out-of-range");
        prop_assert_eq!(back.get("id"), id.as_ref());
    }

    #[test]
    fn zone_text_round_trips_and_folds_into_exactly_its_zones(spans in zone_spans()) {
        let text = spans.iter().map(|(a, b)| if a == b { a.to_string() } else { format!("{a}-{b}") })
            .collect::<Vec<_>>().join(",");
        prop_assert_eq!(parse_text(&text).unwrap(), spans.clone());
        let zones = 49usize;
        let r = ZoneSpec::Text(text).ranges(zones);
        if spans.iter().any(|&(_, b)| b > zones as u64) {
            prop_assert_eq!(r.unwrap_err().code, ErrorCode::OutOfRange);
        } else {
            let mut want = vec![false; zones];
            for (a, b) in &spans {
                want[(*a - 1) as usize..*b as usize].fill(true);
            }
            let mut got = vec![false; zones];
            for z in r.unwrap() {
                got[z.first as usize..=z.last as usize].fill(true);
            }
            prop_assert_eq!(got, want);
        }
    }

    #[test]
    fn any_zone_text_parses_or_is_a_bad_argument(s in "[0-9, -]{0,40}|\\PC{0,40}") {
        if let Err(e) = parse_text(&s) {
            prop_assert_eq!(e.code, ErrorCode::BadArgument);
        }
        let _ = ZoneSpec::Text(s).ranges(49);
    }

    #[test]
    fn any_time_text_resolves_or_is_an_error(s in "\\PC{0,30}|-[0-9]{1,20}[smhd]|20[0-9]{2}-[01][0-9]-[0-3][0-9]T[0-2][0-9]:[0-5][0-9]:[0-5][0-9]Z") {
        let _ = protocol::TimeSpec::Text(s).resolve("from", 1_797_197_943_756_000_000);
    }

    #[test]
    fn any_state_file_is_a_checked_state_or_corrupt(data in vec(any::<u8>(), 0..300)) {
        match persist::parse(Path::new("state.json"), &data) {
            Ok(s) => prop_assert!(s.check().is_ok()),
            Err(e) => prop_assert!(matches!(e, PersistError::Corrupt { .. }), "{e}"),
        }
        filmcd_fuzz::fuzz_state_file(&data);
    }

    #[test]
    fn state_files_round_trip(s in state()) {
        let bytes = serde_json::to_vec(&s).unwrap();
        prop_assert_eq!(persist::parse(Path::new("state.json"), &bytes).unwrap(), s);
    }

    #[test]
    fn a_state_with_a_value_out_of_range_is_corrupt_naming_its_key(
        s in state(), which in any::<bool>(), zone in any::<prop::sample::Index>(),
        bad in prop_oneof![-1e9f64..-0.001, 100.001f64..1e9]
    ) {
        let mut s = s;
        let z = zone.index(s.zones());
        let key = if which { s.manual_pct[z] = bad; "manual_pct" } else { s.sent_pct[z] = bad; "sent_pct" };
        let bytes = serde_json::to_vec(&s).unwrap();
        match persist::parse(Path::new("state.json"), &bytes) {
            Err(PersistError::Corrupt { reason, .. }) => prop_assert!(reason.starts_with(&format!("{key}[{z}]")), "{reason}"),
            other => return Err(TestCaseError::fail(format!("{other:?}"))),
        }
    }

    #[test]
    fn any_text_file_is_parsed_or_refused_with_its_typed_error(data in vec(any::<u8>(), 0..400)) {
        // Every text parser of outside files, through its fuzz body (no panic, errors name
        // the file).
        filmcd_fuzz::fuzz_control_model_file(&data);
        filmcd_fuzz::fuzz_state_space_file(&data);
        filmcd_fuzz::fuzz_fdd_design_file(&data);
        filmcd_fuzz::fuzz_scenario_file(&data);
        filmcd_fuzz::fuzz_line_toml(&data);
    }
}

proptest! {
    // Validating a whole line.toml or realising a model is the slow part.
    #![proptest_config(super::config(96))]

    #[test]
    fn a_shipped_line_toml_with_one_value_changed_loads_or_names_file_and_key(
        line in any::<prop::sample::Index>(), value in toml_value()
    ) {
        let text = shipped_line_toml();
        let lines: Vec<&str> = text.lines().collect();
        let keyed: Vec<usize> = (0..lines.len())
            .filter(|&i| !lines[i].starts_with('#') && !lines[i].starts_with('[') && lines[i].contains(" = "))
            .collect();
        let i = keyed[line.index(keyed.len())];
        let key = lines[i].split(" = ").next().unwrap();
        let mut changed: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        changed[i] = format!("{key} = {value}");
        let path = Path::new("edited/line.toml");
        if let Err(e) = RuntimeConfig::from_toml(path, &changed.join("\n")) {
            prop_assert_eq!(&e.file, path);
            prop_assert!(!e.key.is_empty(), "no key named for {key} = {value}: {e}");
            prop_assert!(!e.reason.is_empty());
        }
    }

    #[test]
    fn state_space_model_files_round_trip(
        zones in 2usize..8, kp in 0.05f64..0.5, sigma2 in 1.0f64..6.0, alpha in 0.1f64..0.9, delay in 0usize..3
    ) {
        let m = ControlModel {
            zones,
            lanes: 4 * zones,
            kp,
            sigma2,
            lanes_per_zone: 4.0,
            centre_offset: 1.5,
            alpha,
            delay,
            zone_centres: None,
        };
        let modal = ModalModel::realise(&m, ModeSelection::Count(zones.min(4))).unwrap();
        let model = modal.to_full().unwrap();
        let id = IdentifiedModel {
            meta: IdentMeta {
                method: "cd-modal".into(),
                block_rows: 4,
                order: model.states(),
                order_rule: "fixed".into(),
                singular_values: vec![],
                feedthrough: false,
                spectral_radius_estimated: alpha,
                spectral_radius: alpha,
                stability_enforced: None,
                fit_percent: vec![99.0; model.outputs()],
                data_hash: "0".into(),
                estimation_samples: 1,
                validation_samples: 1,
            },
            model,
            modal: Some(modal),
        };
        let text = toml::to_string(&id.to_file()).unwrap();
        let back = parse_state_space(Path::new("m.toml"), &text).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(back, id);
    }
}
