//! Plant config and scenario files: shipped files parse, bad ones are refused with file, key, reason.

use std::path::PathBuf;

use filmcd_plant::config::{ConfigError, LineModelConfig, PlantConfig};
use filmcd_plant::heaters::HeaterFault;
use filmcd_plant::scenario::{EventKind, Scenario, ScenarioError};

fn runtime_config(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../runtime-config")
        .join(name)
}

#[test]
fn shipped_die_response_config_parses_to_the_thesis_line() {
    let cfg = PlantConfig::load(runtime_config("plant-die-response.toml")).unwrap();
    let LineModelConfig::DieResponse(p) = &cfg.line.model else {
        panic!("not die-response")
    };
    assert_eq!((p.spatial.zones, p.spatial.lanes), (49, 245));
    assert_eq!(
        (p.kp, p.spatial.sigma2, p.spatial.lanes_per_zone),
        (0.15, 5.5, 5.0)
    );
    assert_eq!(
        cfg.can.get("zones_per_node").and_then(|v| v.as_integer()),
        Some(8)
    );
    let line = cfg.line.build().unwrap();
    assert_eq!(line.zones(), 49);
}

fn invalid(text: &str) -> (String, String, String) {
    match PlantConfig::parse(text, "bad.toml") {
        Err(ConfigError::Invalid { file, key, reason }) => (file, key, reason),
        other => panic!("expected Invalid, got {other:?}"),
    }
}

#[test]
fn config_errors_name_file_key_and_reason() {
    let (file, key, reason) = invalid("[line]\nmodel = \"die-response\"\nline_speed_m_s = -5\n");
    assert_eq!(
        (file.as_str(), key.as_str()),
        ("bad.toml", "line.line_speed_m_s")
    );
    assert_eq!(reason, "must be a positive number, got -5");
    let (_, key, reason) = invalid("[line]\nmodel = \"die-response\"\nkp = nan\n");
    assert_eq!(key, "line.kp");
    assert!(reason.contains("NaN"), "{reason}");
    let (_, key, _) =
        invalid("[line]\nmodel = \"die-response\"\n[line.disturbance]\nmd_period_s = inf\n");
    assert_eq!(key, "line.disturbance.md_period_s");
    let (_, key, _) = invalid("[line]\nmodel = \"blown-film\"\n");
    assert_eq!(key, "line.model");
    let (_, key, _) = invalid("[line]\nmodel = \"die-response\"\nzones = 50\nlanes = 10\n");
    assert_eq!(key, "line.lanes");
}

#[test]
fn config_unknown_key_is_refused_naming_it() {
    let err = PlantConfig::parse("[line]\nmodel = \"die-response\"\nspeeed = 3\n", "bad.toml")
        .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.starts_with("bad.toml: ") && msg.contains("speeed"),
        "{msg}"
    );
}

#[test]
fn every_shipped_scenario_parses() {
    let names = [
        "sim1-steady",
        "sim2-fastnip",
        "sim3-massflow",
        "stuck-bolt",
        "silent-node",
        "gauge-bias",
        "scan-gap",
        "gauge-reboot",
        "heater-fault",
        "line-events",
    ];
    for name in names {
        let s = Scenario::load(runtime_config(&format!("scenarios/{name}.toml"))).unwrap();
        assert_eq!(s.name, name);
    }
}

#[test]
fn malformed_scenario_is_refused_with_file_key_and_reason() {
    let text = "name = \"x\"\n[[event]]\nkind = \"stuck-bolt\"\n[[event]]\nkind = \"stuck-bolt\"\nbolt = 0\n";
    match Scenario::parse(text, "x.toml") {
        Err(ScenarioError::Invalid { file, key, reason }) => {
            assert_eq!((file.as_str(), key.as_str()), ("x.toml", "event[0].bolt"));
            assert!(reason.contains("required"), "{reason}");
        }
        other => panic!("expected Invalid, got {other:?}"),
    }
    let bad = [
        (
            "[[event]]\nkind = \"stuck-bolt\"\nbolt = 0\n",
            "event[0].bolt",
        ),
        (
            "[[event]]\nkind = \"gauge-bias\"\nbias_pct = nan\n",
            "event[0].bias_pct",
        ),
        (
            "[[event]]\nkind = \"scan-gap\"\nstart_s = 5.0\n",
            "event[0].end_s",
        ),
        (
            "[[event]]\nkind = \"scan-gap\"\nstart_s = 5.0\nend_s = 4.0\n",
            "event[0].end_s",
        ),
        (
            "[[event]]\nkind = \"stuck-bolt\"\nbolt = 2\nbias_pct = 1.0\n",
            "event[0].bias_pct",
        ),
        (
            "[[event]]\nkind = \"speed-variation\"\namplitude_pct = 10.0\nhold_s = -1.0\n",
            "event[0].hold_s",
        ),
        ("[[event]]\nkind = \"melt-fracture\"\n", "event[0].kind"),
        (
            "[[event]]\nkind = \"heater-fault\"\nbolt = 3\nfault = \"meltdown\"\n",
            "event[0].fault",
        ),
        (
            "[[event]]\nkind = \"heater-fault\"\nbolt = 3\n",
            "event[0].fault",
        ),
        (
            "[[event]]\nkind = \"stuck-bolt\"\nbolt = 3\nfault = \"open-circuit\"\n",
            "event[0].fault",
        ),
        (
            "[[event]]\nkind = \"gauge-traverse-reset\"\nstart_s = 5.0\nend_s = 6.0\n",
            "event[0].end_s",
        ),
        (
            "[[event]]\nkind = \"line-stop\"\nstart_s = 5.0\n",
            "event[0].end_s",
        ),
        (
            "[[event]]\nkind = \"line-stop\"\nend_s = 6.0\nspeed_pct = 80.0\n",
            "event[0].speed_pct",
        ),
        (
            "[[event]]\nkind = \"speed-ramp\"\nend_s = 6.0\namplitude_pct = 0.0\n",
            "event[0].amplitude_pct",
        ),
        (
            "[[event]]\nkind = \"sheet-break\"\nend_s = 6.0\nspeed_pct = 1.0\n",
            "event[0].speed_pct",
        ),
        (
            "[[event]]\nkind = \"grade-change\"\nend_s = 6.0\nspeed_pct = -75.0\n",
            "event[0].speed_pct",
        ),
        (
            "[[event]]\nkind = \"grade-change\"\nspeed_pct = -68.4\n",
            "event[0].end_s",
        ),
    ];
    for (body, want) in bad {
        match Scenario::parse(&format!("name = \"x\"\n{body}"), "x.toml") {
            Err(ScenarioError::Invalid { key, .. }) => assert_eq!(key, want, "{body}"),
            other => panic!("{body}: expected Invalid, got {other:?}"),
        }
    }
    let err = Scenario::parse(
        "name = \"x\"\n[[event]]\nkind = \"scan-gap\"\nstrat_s = 1\n",
        "x.toml",
    )
    .unwrap_err();
    assert!(
        matches!(&err, ScenarioError::Parse { file, reason } if file == "x.toml" && reason.contains("strat_s"))
    );
}

#[test]
fn massflow_scenario_varies_within_ten_percent_only_from_3000_s() {
    let s = Scenario::load(runtime_config("scenarios/sim3-massflow.toml")).unwrap();
    assert_eq!(s.active_at(2999.0).mass_flow_multiplier, 1.0);
    let values: Vec<f64> = (0..2000)
        .map(|i| s.active_at(3000.0 + i as f64 * 1.7).mass_flow_multiplier)
        .collect();
    assert!(values.iter().all(|m| (0.9..=1.1).contains(m)));
    let (lo, hi) = values
        .iter()
        .fold((2.0f64, 0.0f64), |(lo, hi), m| (lo.min(*m), hi.max(*m)));
    assert!(hi - lo > 0.1, "too little variation: {lo}..{hi}");
    assert_eq!(
        s.active_at(3100.0),
        s.active_at(3100.0),
        "not a pure function of time"
    );
}

#[test]
fn fault_scenarios_apply_only_in_their_windows() {
    let stuck = Scenario::load(runtime_config("scenarios/stuck-bolt.toml")).unwrap();
    assert!(stuck.active_at(1499.0).stuck_zones.is_empty());
    assert_eq!(stuck.active_at(1500.0).stuck_zones, vec![2]);
    assert_eq!(stuck.events[0].kind, EventKind::StuckBolt { zone: 2 });
    let gap = Scenario::load(runtime_config("scenarios/scan-gap.toml")).unwrap();
    assert!(
        !gap.active_at(1499.9).scan_gap
            && gap.active_at(1500.0).scan_gap
            && !gap.active_at(1800.0).scan_gap
    );
    let silent = Scenario::load(runtime_config("scenarios/silent-node.toml")).unwrap();
    assert_eq!(silent.active_at(2000.0).silent_nodes, vec![2]);
    assert!(silent.active_at(2600.0).silent_nodes.is_empty());
    let faults = Scenario::load(runtime_config("scenarios/heater-fault.toml")).unwrap();
    assert!(faults.active_at(1499.0).heater_faults.is_empty());
    assert_eq!(
        faults.active_at(2500.0).heater_faults,
        vec![
            (11, HeaterFault::OverTemperature),
            (29, HeaterFault::OpenCircuit)
        ]
    );
    assert!(faults.active_at(3000.0).heater_faults.is_empty());
    let bias = Scenario::load(runtime_config("scenarios/gauge-bias.toml")).unwrap();
    assert_eq!(
        (
            bias.active_at(0.0).gauge_bias_pct,
            bias.active_at(1600.0).gauge_bias_pct
        ),
        (0.0, 15.0)
    );
    let reboot = Scenario::load(runtime_config("scenarios/gauge-reboot.toml")).unwrap();
    assert_eq!(
        (
            reboot.active_at(299.9).gauge_traverse_resets,
            reboot.active_at(300.0).gauge_traverse_resets,
            reboot.active_at(5000.0).gauge_traverse_resets
        ),
        (0, 1, 1),
        "a one-shot event counts once from its start"
    );
}

#[test]
fn shipped_first_principles_configs_build_their_presets() {
    for (name, want_um) in [("plant-fp-sc1.toml", 79.0), ("plant-fp-sc2.toml", 250.0)] {
        let cfg = PlantConfig::load(runtime_config(name)).unwrap();
        assert!(
            matches!(cfg.line.model, LineModelConfig::FirstPrinciples { .. }),
            "{name}"
        );
        let line = cfg.line.build().unwrap();
        let mut prof = vec![0.0; line.lanes()];
        line.true_lane_profile_um(&mut prof);
        let mean = prof.iter().sum::<f64>() / prof.len() as f64;
        assert!((mean / want_um - 1.0).abs() < 0.1, "{name}: mean {mean} µm");
    }
    let (_, key, _) =
        invalid("[line]\nmodel = \"first-principles\"\n[line.fp]\npreset = \"sc9\"\n");
    assert_eq!(key, "line.fp.preset");
    let (_, key, _) = invalid("[line]\nmodel = \"first-principles\"\n");
    assert_eq!(key, "line.fp");
}

#[test]
fn line_events_set_the_plcs_picture_and_speed_changes_outlast_their_event() {
    let s = Scenario::load(runtime_config("scenarios/line-events.toml")).unwrap();
    let at = |t: f64| s.active_at(t);
    let a = at(100.0);
    assert!(a.line_running && !a.sheet_break && !a.gauge_parked);
    assert_eq!(a.speed_multiplier, 1.0);
    assert!(!at(400.0).line_running);
    // The restart is 10 % faster, for ever after.
    assert!((at(600.0).speed_multiplier - 1.1).abs() < 1e-12);
    assert!(at(850.0).sheet_break && at(850.0).line_running);
    assert!(at(1150.0).gauge_parked);
    // The ramp: halfway at 1350 s, −20 % from 1400 s on, on top of the restart's +10 %.
    assert!((at(1350.0).speed_multiplier - 1.1 * 0.9).abs() < 1e-12);
    assert!((at(1800.0).speed_multiplier - 1.1 * 0.8).abs() < 1e-12);
    assert_eq!(at(1575.0).silent_nodes, [112]);
    assert!(at(1700.0).silent_nodes.is_empty() && !at(1640.0).silent_nodes.is_empty());
}

#[test]
fn a_grade_change_ramps_the_whole_lines_speed_and_stays() {
    let s = Scenario::parse(
        "name = \"g\"\n[[event]]\nkind = \"grade-change\"\nstart_s = 100.0\nend_s = 200.0\n\
         speed_pct = -68.4\n",
        "g.toml",
    )
    .unwrap();
    assert_eq!(s.active_at(99.0).line_speed_multiplier, 1.0);
    assert!((s.active_at(150.0).line_speed_multiplier - (1.0 - 0.342)).abs() < 1e-12);
    let end = s.active_at(5000.0);
    assert!((end.line_speed_multiplier - 0.316).abs() < 1e-12);
    assert_eq!(
        end.speed_multiplier, 1.0,
        "the fast nip's own multiplier stays"
    );
}
