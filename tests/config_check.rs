//! `filmcd check-config`: shipped files are valid; every error names file, key path and reason.

mod common;

use std::process::Command;

fn check(text: &str) -> (i32, String, String) {
    let dir = common::WorkDir::new("cfg");
    let f = dir.join("line.toml");
    std::fs::write(&f, text).unwrap();
    let out = Command::new(common::filmcd_bin())
        .arg("check-config")
        .arg(&f)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).replace(&format!("{}", f.display()), "FILE"),
    )
}

fn shipped() -> String {
    std::fs::read_to_string(common::repo().join("runtime-config/line.toml")).unwrap()
}

#[test]
fn shipped_line_config_is_valid() {
    let out = Command::new(common::filmcd_bin())
        .arg("check-config")
        .arg(common::repo().join("runtime-config/line.toml"))
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "ok");
}

#[test]
fn negative_period_names_file_key_and_reason() {
    let text = shipped().replace("period_ms = 10.0", "period_ms = -5");
    let (code, _, err) = check(&text);
    assert_eq!(code, 2);
    assert_eq!(
        err.trim(),
        "FILE: scheduler.period_ms: must be a positive number (at most 10000), got -5"
    );
}

#[test]
fn nan_and_infinity_fail_range_checks() {
    for bad in ["nan", "inf", "-inf"] {
        let (code, _, err) = check(&shipped().replace(
            "max_move_pct = 5.0\n# Writer",
            &format!("max_move_pct = {bad}\n# Writer"),
        ));
        assert_eq!(code, 2, "{bad}");
        assert!(
            err.contains("writer.max_move_pct: must be between"),
            "{bad}: {err}"
        );
    }
    let (code, _, err) = check(&shipped().replace("kp = 0.15", "kp = nan"));
    assert_eq!(code, 2);
    assert!(err.contains("control.model.kp"), "{err}");
}

#[test]
fn unknown_key_is_refused_with_its_path() {
    let (code, _, err) =
        check(&shipped().replace("[scheduler]\n", "[scheduler]\nperiod_sec = 1\n"));
    assert_eq!(code, 2);
    assert!(
        err.contains("FILE: scheduler: unknown field `period_sec`")
            || err.contains("FILE: scheduler.period_sec"),
        "{err}"
    );
}

#[test]
fn wrong_type_and_bad_choice_are_named() {
    let (code, _, err) = check(&shipped().replace("zones = 49", "zones = \"many\""));
    assert_eq!(code, 2);
    assert!(err.contains("FILE: line.zones:"), "{err}");
    let (code, _, err) =
        check(&shipped().replace("transport = \"cannelloni\"", "transport = \"usb\""));
    assert_eq!(code, 2);
    assert_eq!(
        err.trim(),
        "FILE: can.transport: must be \"cannelloni\" or \"socketcan\", got \"usb\""
    );
    let (code, _, err) = check(&shipped().replace("[lanemap]\n", "[lanemap]\nlanes = 100\n"));
    assert_eq!(code, 2);
    assert!(err.contains("lanemap.lanes: is set by line.lanes"), "{err}");
}

#[test]
fn budget_above_period_and_bad_syntax_are_refused() {
    let (code, _, err) = check(&shipped().replacen("budget_ms = 2.0", "budget_ms = 20.0", 1));
    assert_eq!(code, 2);
    assert!(
        err.contains("tasks.gauge_ingest.budget_ms: must not exceed scheduler.period_ms"),
        "{err}"
    );
    let (code, _, err) = check("[line\nid=1");
    assert_eq!(code, 2);
    assert!(err.starts_with("FILE: not valid TOML"), "{err}");
    let (code, _, err) = check("[scheduler]\nperiod_ms = 1.0\n");
    assert_eq!(code, 2);
    assert!(err.contains("line"), "{err}");
}

#[test]
fn gauge_source_and_traverse_keys_are_checked_naming_the_key() {
    let cases = [
        (
            "source = \"127.0.0.1\"",
            "source = \"gauge-1\"",
            "gauge.source: must be the gauge's IP address",
        ),
        (
            "traverse_resync_count = 3",
            "traverse_resync_count = 0",
            "gauge.traverse_resync_count: must be an integer between 1 and 1000, got 0",
        ),
        (
            "traverse_jump_max = 1000",
            "traverse_jump_max = -1",
            "gauge.traverse_jump_max: must be an integer between 1 and 1000000, got -1",
        ),
        (
            "no_traverse_timeout_s = 120.0",
            "no_traverse_timeout_s = 0.0",
            "gauge.no_traverse_timeout_s: must be between",
        ),
    ];
    for (good, bad, want) in cases {
        assert!(shipped().contains(good), "{good}");
        let (code, _, err) = check(&shipped().replace(good, bad));
        assert_eq!(code, 2, "{bad}");
        assert!(err.contains(want), "{bad}: {err}");
    }
    let (code, _, err) =
        check(&shipped().replace("source = \"127.0.0.1\"", "source = \"192.0.2.7:5000\""));
    assert_eq!(code, 0, "address and port: {err}");
}

#[test]
fn a_speed_schedule_is_checked_naming_the_point_and_needs_the_line_speed() {
    let centres = |shift: f64| {
        (0..49)
            .map(|z| format!("{:.2}", 5.0 * z as f64 + 2.0 + shift))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let with = |points: &str, signals: &str| {
        shipped()
            .replace("# points = [", &format!("points = [{points}]\n# ["))
            .replace("source = \"none\"", signals)
    };
    let good = format!(
        "{{ speed_m_min = 120.0, delay = 3, zone_centre_lanes = [{}] }}, \
         {{ speed_m_min = 150.0, delay = 2, zone_centre_lanes = [{}] }}",
        centres(-0.5),
        centres(0.0)
    );
    let (code, out, err) = check(&with(&good, "source = \"can\""));
    assert_eq!((code, out.trim()), (0, "ok"), "{err}");
    // The schedule follows the PLC's speed: without line signals it is refused.
    let (code, _, err) = check(&with(&good, "source = \"none\""));
    assert_eq!(code, 2);
    assert!(
        err.contains("control.schedule.points: needs the line speed"),
        "{err}"
    );
    // Speeds must increase from point to point; the key names the point.
    let (code, _, err) = check(&with(&good.replace("150.0", "100.0"), "source = \"can\""));
    assert_eq!(code, 2);
    assert!(
        err.contains("control.schedule.points[1].speed_m_min"),
        "{err}"
    );
    let short = good.replace(
        &format!(", {}]", centres(0.0).rsplit(", ").next().unwrap()),
        "]",
    );
    let (code, _, err) = check(&with(&short, "source = \"can\""));
    assert_eq!(code, 2);
    assert!(
        err.contains("control.schedule.points[1].zone_centre_lanes") && err.contains("got 48"),
        "{err}"
    );
}

#[test]
fn the_first_principles_grade_recipes_load_with_their_measured_models() {
    let dir = common::WorkDir::new("grades");
    let text = shipped().replace(
        "\ndir = \"\"\n",
        &format!(
            "\ndir = \"{}\"\n",
            common::repo().join("runtime-config/recipes-fp").display()
        ),
    );
    let f = dir.join("line.toml");
    std::fs::write(&f, text).unwrap();
    let cfg = filmcd::config::RuntimeConfig::load(&f).unwrap_or_else(|e| panic!("{e}"));
    let grades: Vec<(&str, usize, f64)> = cfg
        .recipes
        .iter()
        .map(|r| {
            let m = r
                .controllers
                .model
                .as_ref()
                .expect("a grade carries its model");
            (
                r.name.as_str(),
                m.delay,
                r.controllers.operating_mean_pct.unwrap(),
            )
        })
        .collect();
    // SC2's slower line: a delay three times SC1's, from its own bump tests.
    assert_eq!(grades, [("sc1", 2, 50.0), ("sc2", 6, 50.0)]);
    // A line of another size refuses them, naming the model file.
    let small = std::fs::read_to_string(&f)
        .unwrap()
        .replace("zones = 49", "zones = 20")
        .replace("lanes = 245", "lanes = 100");
    std::fs::write(&f, small).unwrap();
    let e = filmcd::config::RuntimeConfig::load(&f).unwrap_err();
    assert!(
        e.file.ends_with("model-fp-sc1.toml") && e.key == "zones",
        "{e}"
    );
}
