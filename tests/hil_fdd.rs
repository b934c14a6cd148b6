//! The fault monitor in the running product (thesis ch. 6), plant and runtime as separate
//! processes in lockstep (`filmcd demo --lockstep`):
//!
//! 1. a fault-free run is recorded (`filmcd demo --record`);
//! 2. `filmcd fdd design --config <its line.toml> --record <its recording>` designs the
//!    generators on the controllers' model and sets the thresholds from that run;
//! 3. runs with other disturbance seeds (`FAULTY_SEEDS`): die bolt `STUCK_BOLT` stuck from
//!    `ONSET_S`, and a CD disturbance step shaped like that bolt's response from `STEP_S`, so
//!    the loop asks it to move. The demo's `alarms` (the runtime's own alarm model) must hold
//!    an `actuator-fault` naming that zone as the first fault alarm after the onset, and no
//!    fault alarm annunciated before it. In the closed-loop start transient a fault alarm may
//!    be raised suppressed (the loop settling, `fdd.settle_traverses`): printed, and none
//!    after the settle. With `--fdd-response exclude` (last seed) the zone is excluded and the
//!    exclusion audited;
//! 4. runs with a dead element from `ONSET_S` (`DEAD_BOLTS`: a zone in auto and an edge zone):
//!    the first fault alarm after the onset is `actuator-fault` naming that bolt, and no
//!    device alarm but that zone's saturation (its heater reports normally);
//! 5. `filmcd fdd evaluate` on the fault-free recording finds the runtime's own traverses.
//!
//! Figures (traverses from the step to the alarm) are printed for BENCHMARKS.md.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

/// The shipped line, whose controllers' model (α, d per 21.4 s traverse) the design is made on.
const ZONES: usize = 49;
/// Process seconds per traverse at 49 zones: (4900 + 2·100) mm / 250 mm/s + 1 s dwell.
const TRAVERSE_S: f64 = 21.4;
const STUCK_BOLT: u32 = 25;
const ONSET_S: f64 = 1500.0;
const STEP_S: f64 = 1600.0;
/// The fault-free run: over 200 closed-loop traverses for the thresholds.
const CLEAN_S: f64 = 5500.0;
const FAULTY_S: f64 = 2400.0;
/// The loop closes after 4 open-loop traverses (~90 s) and settles for the shipped
/// `fdd.settle_traverses` (20): the fault alarms are suppressed until about traverse 24.
const SETTLE_END_S: f64 = 25.0 * TRAVERSE_S;
const FAULTY_SEEDS: [u64; 3] = [2, 3, 4];
/// Dead elements from `ONSET_S` (bolt, disturbance seed): a zone in auto and an edge zone.
const DEAD_BOLTS: [(u32, u64); 2] = [(20, 2), (1, 4)];
const FAULT_ALARMS: [&str; 2] = ["actuator-fault", "gauge-fault"];
/// The device diagnostics beside the model (the writer's readback and saturation checks).
const DEVICE_ALARMS: [&str; 2] = ["actuator-readback", "actuator-saturated"];

fn demo(work: &Path, seed: u64, duration_s: f64, extra: &[&str]) -> serde_json::Value {
    demo_in(
        &common::repo().join("runtime-config"),
        work,
        seed,
        duration_s,
        extra,
    )
}

fn demo_in(
    config_dir: &Path,
    work: &Path,
    seed: u64,
    duration_s: f64,
    extra: &[&str],
) -> serde_json::Value {
    let repo = common::repo();
    let out = Command::new(common::filmcd_bin())
        .current_dir(&repo)
        .args(["demo", "--lockstep", "--json", "--time-scale", "100"])
        .args(["--zones", &ZONES.to_string(), "--seed", &seed.to_string()])
        .args(["--duration", &duration_s.to_string()])
        .arg("--config-dir")
        .arg(config_dir)
        .arg("--work-dir")
        .arg(work)
        .args(extra)
        .output()
        .expect("start filmcd demo");
    assert!(
        out.status.success(),
        "demo failed ({}); stderr:\n{}\nwork dir {}",
        out.status,
        String::from_utf8_lossy(&out.stderr),
        work.display()
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("summary not JSON ({e}): {line}"))
}

fn filmcd(args: &[&str]) -> String {
    let out = Command::new(common::filmcd_bin())
        .current_dir(common::repo())
        .args(args)
        .output()
        .expect("start filmcd");
    assert!(
        out.status.success(),
        "filmcd {args:?} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn alarms(v: &serde_json::Value) -> Vec<(String, Option<u64>, f64)> {
    raised(v, |_| true)
}

/// The summary's alarms raised as `suppressed` (`true`) or annunciated (`false`).
fn alarms_raised_suppressed(v: &serde_json::Value, suppressed: bool) -> Vec<Alarm> {
    raised(v, |a| {
        (a["raised_as"].as_str() == Some("suppressed")) == suppressed
    })
}

fn raised(v: &serde_json::Value, keep: impl Fn(&serde_json::Value) -> bool) -> Vec<Alarm> {
    v["alarms"]
        .as_array()
        .expect("alarms in the summary")
        .iter()
        .filter(|a| keep(a))
        .map(|a| {
            (
                a["name"].as_str().unwrap_or_default().to_string(),
                a["zone"].as_u64(),
                a["raised_s"].as_f64().unwrap_or(f64::NAN),
            )
        })
        .collect()
}

type Alarm = (String, Option<u64>, f64);

/// Runs `scenario` with the monitor on: no fault alarm annunciated before the onset (those of
/// the closed-loop start transient are suppressed while the loop settles), and the first one
/// after the onset is `actuator-fault` naming `bolt`. Returns when it was raised, and the
/// device alarms of the run.
fn first_fault(
    work: &Path,
    seed: u64,
    scenario: &Path,
    design: &Path,
    bolt: u32,
    extra: &[&str],
) -> (f64, Vec<Alarm>) {
    let mut args = vec!["--scenario", s(scenario), "--fdd-design", s(design)];
    args.extend_from_slice(extra);
    let v = demo(work, seed, FAULTY_S, &args);
    let all = alarms(&v);
    let is_fault = |(n, _, _): &&Alarm| FAULT_ALARMS.contains(&n.as_str());
    let suppressed = alarms_raised_suppressed(&v, true);
    let settling: Vec<_> = suppressed.iter().filter(is_fault).collect();
    eprintln!(
        "FIGURE seed {seed}: fault alarms raised suppressed (the loop settling): {settling:?}"
    );
    assert!(
        settling.iter().all(|(_, _, t)| *t < SETTLE_END_S),
        "seed {seed}: fault alarms suppressed after the settle: {settling:?}"
    );
    let annunciated = alarms_raised_suppressed(&v, false);
    let faults: Vec<_> = annunciated.iter().filter(is_fault).collect();
    let before: Vec<_> = faults.iter().filter(|(_, _, t)| *t < ONSET_S).collect();
    assert!(
        before.is_empty(),
        "seed {seed}: fault alarms annunciated before the onset: {before:?}"
    );
    let first = faults
        .iter()
        .find(|(_, _, t)| *t >= ONSET_S)
        .unwrap_or_else(|| panic!("seed {seed}: no fault alarm after the onset: {all:?}"));
    assert_eq!(
        (first.0.as_str(), first.1),
        ("actuator-fault", Some(u64::from(bolt))),
        "seed {seed}: the first fault alarm after the onset names bolt {bolt}: {faults:?}"
    );
    let device = all
        .iter()
        .filter(|(n, _, _)| DEVICE_ALARMS.contains(&n.as_str()))
        .cloned()
        .collect();
    (first.2, device)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

#[test]
fn a_stuck_bolt_asked_to_move_raises_actuator_fault_naming_its_zone() {
    let root: PathBuf = std::env::temp_dir().join(common::unique("hilfdd"));
    std::fs::create_dir_all(&root).unwrap();
    let (clean, faulty) = (root.join("clean"), root.join("faulty"));
    let rec = root.join("clean.rec");
    let design = root.join("design.toml");

    // 1. Fault-free, recorded.
    let v = demo(&clean, 1, CLEAN_S, &["--record", s(&rec)]);
    let clean_faults: Vec<_> = alarms(&v)
        .into_iter()
        .filter(|(n, _, _)| FAULT_ALARMS.contains(&n.as_str()))
        .collect();
    assert!(
        clean_faults.is_empty(),
        "no monitor yet, no fault alarm: {clean_faults:?}"
    );
    let clean_device: Vec<_> = alarms(&v)
        .into_iter()
        .filter(|(n, _, _)| DEVICE_ALARMS.contains(&n.as_str()))
        .collect();
    assert!(
        clean_device.is_empty(),
        "{CLEAN_S} s fault-free: no device alarm: {clean_device:?}"
    );
    assert!(
        alarms(&v).is_empty(),
        "{CLEAN_S} s fault-free: no alarm at all (no picketing either): {:?}",
        alarms(&v)
    );

    // 2. The design, thresholds from that run.
    let cfg = clean.join("line.toml");
    let printed = filmcd(&[
        "fdd",
        "design",
        "--config",
        s(&cfg),
        "--record",
        s(&rec),
        "--out",
        s(&design),
        "--traverse-s",
        &TRAVERSE_S.to_string(),
    ]);
    eprintln!("{printed}");
    assert!(printed.contains("thresholds from"), "{printed}");
    assert_eq!(
        printed.lines().filter(|l| l.starts_with("bolt ")).count(),
        ZONES,
        "one generator per bolt: {printed}"
    );

    // 3. Another disturbance seed, bolt stuck, then asked to move.
    let scenario = root.join("stuck.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"stuck-then-step\"\nseed = 3\n\
             [[event]]\nkind = \"stuck-bolt\"\nstart_s = {ONSET_S}\nbolt = {STUCK_BOLT}\n\
             [[event]]\nkind = \"cd-step\"\nstart_s = {STEP_S}\nbolt = {STUCK_BOLT}\namplitude_pct = 1.0\n"
        ),
    )
    .unwrap();
    for seed in FAULTY_SEEDS {
        let exclude = seed == FAULTY_SEEDS[FAULTY_SEEDS.len() - 1];
        let work = faulty.join(format!("seed{seed}"));
        let extra: &[&str] = if exclude {
            &["--fdd-response", "exclude"]
        } else {
            &[]
        };
        let (t, device) = first_fault(&work, seed, &scenario, &design, STUCK_BOLT, extra);
        // The stuck heater reports the setpoint it keeps: the device check names the same zone
        // once the loop has asked it to move, and nothing else.
        assert!(
            matches!(device.as_slice(), [(n, Some(z), t)] if n == "actuator-readback" && *z == u64::from(STUCK_BOLT) && *t > ONSET_S),
            "seed {seed}: one actuator-readback, in zone {STUCK_BOLT}, after the onset: {device:?}"
        );
        eprintln!(
            "FIGURE seed {seed}: stuck bolt {STUCK_BOLT}: actuator-readback at {:.1} s, {:.1} traverses after the step at {STEP_S} s",
            device[0].2,
            (device[0].2 - STEP_S) / TRAVERSE_S
        );
        eprintln!(
            "FIGURE seed {seed}: stuck bolt {STUCK_BOLT}: actuator-fault at {t:.1} s, {:.1} traverses after the step at {STEP_S} s (onset {ONSET_S} s)",
            (t - STEP_S) / TRAVERSE_S
        );
        if exclude {
            // The writer excluded the zone, and the socket audited it.
            let log =
                common::strip_ansi(&std::fs::read_to_string(work.join("runtime.err")).unwrap());
            let excluded = log
                .lines()
                .find(|l| l.contains("zone excluded from control"))
                .unwrap_or_else(|| panic!("no exclusion in the runtime's log: {}", work.display()));
            assert!(
                excluded.contains(&format!("zone={STUCK_BOLT}")),
                "{excluded}"
            );
            assert!(
                log.lines().any(|l| l.contains("zone-exclusion")
                    && l.contains(&format!("zone {STUCK_BOLT}"))
                    && l.contains("excluded")),
                "no audit record of the exclusion"
            );
        }
    }

    // 4. A dead element (the heater reports normally, no heat reaches the die): only the
    //    model-based residual can name it, in a zone the loop drives and in an edge zone, which
    //    the loop never moves.
    for (bolt, seed) in DEAD_BOLTS {
        let scenario = root.join(format!("dead{bolt}.toml"));
        std::fs::write(
            &scenario,
            format!(
                "name = \"dead-element\"\nseed = 3\n\
                 [[event]]\nkind = \"dead-element\"\nstart_s = {ONSET_S}\nbolt = {bolt}\n"
            ),
        )
        .unwrap();
        let work = faulty.join(format!("dead{bolt}"));
        let (t, device) = first_fault(&work, seed, &scenario, &design, bolt, &[]);
        eprintln!(
            "FIGURE seed {seed}: dead element on bolt {bolt}: actuator-fault at {t:.1} s, {:.1} traverses after the onset at {ONSET_S} s; device alarms {device:?}",
            (t - ONSET_S) / TRAVERSE_S
        );
        // Its heater follows what it is sent: no readback alarm; the loop may drive the zone
        // to its limit trying to make up the lost heat, which is the zone's own saturation.
        assert!(
            device
                .iter()
                .all(|(n, z, _)| n == "actuator-saturated" && *z == Some(u64::from(bolt))),
            "seed {seed}: dead bolt {bolt}: device alarms only its own saturation: {device:?}"
        );
    }

    // 5. Offline evaluation of the recording through the same design.
    let csv = root.join("residuals.csv");
    let printed = filmcd(&[
        "fdd",
        "evaluate",
        "--config",
        s(&cfg),
        "--record",
        s(&rec),
        "--design",
        s(&design),
        "--csv",
        s(&csv),
    ]);
    eprintln!("{printed}");
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert!(
        rows.lines().count() > 200,
        "a residual row per traverse: {} rows",
        rows.lines().count()
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A CD disturbance beyond a bolt's reach (a 15 % step shaped like bolt 20's response: the
/// loop would need a move of about 100 %) drives that bolt to its limit: the heater follows,
/// so no readback alarm, but its output sits at the end of its range and `actuator-saturated`
/// names the zone; no other zone and nothing before the step.
#[test]
fn a_disturbance_beyond_a_bolts_reach_raises_actuator_saturated_in_its_zone() {
    const BOLT: u32 = 20;
    const STEP_AT_S: f64 = 600.0;
    let root: PathBuf = std::env::temp_dir().join(common::unique("hilsat"));
    std::fs::create_dir_all(&root).unwrap();
    let scenario = root.join("step.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"beyond-reach\"\nseed = 3\n\
             [[event]]\nkind = \"cd-step\"\nstart_s = {STEP_AT_S}\nbolt = {BOLT}\namplitude_pct = 15.0\n"
        ),
    )
    .unwrap();
    let v = demo(&root.join("run"), 3, 1500.0, &["--scenario", s(&scenario)]);
    let all = alarms(&v);
    assert!(
        matches!(all.as_slice(), [(n, Some(z), t)] if n == "actuator-saturated" && *z == u64::from(BOLT) && *t > STEP_AT_S),
        "one alarm, actuator-saturated in zone {BOLT} after the step: {all:?}"
    );
    eprintln!(
        "FIGURE beyond reach: actuator-saturated in zone {BOLT} at {:.1} s ({:.1} traverses after the step; the shipped 60 s debounce is {:.1} of them)",
        all[0].2,
        (all[0].2 - STEP_AT_S) / TRAVERSE_S,
        60.0 / TRAVERSE_S
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// The controllers' model misaligned with the bolts by half a zone (`[control.model]`
/// `centre_offset` −2 → 0.5 lanes: every response centred 2.5 lanes off the bolt's true one;
/// the plant unchanged). The alignment estimate names the shift, with its sign, and
/// `mapping-misaligned` is raised with every controller; the IMC also makes the setpoints
/// alternate zone to zone where the error tells most, and `picketing` is raised; the
/// industrial controller, whose smoothing damps that, does not picket. The shipped model, with
/// the same seed, raises nothing (the fault-free run of the test above).
#[test]
fn a_model_half_a_zone_off_raises_mapping_misaligned_and_makes_the_imc_picket() {
    let root: PathBuf = std::env::temp_dir().join(common::unique("hilpicket"));
    let config = root.join("config");
    std::fs::create_dir_all(config.join("recipes")).unwrap();
    let shipped = common::repo().join("runtime-config");
    for dir in ["", "recipes"] {
        for e in std::fs::read_dir(shipped.join(dir)).unwrap() {
            let e = e.unwrap();
            if e.file_type().unwrap().is_file() {
                std::fs::copy(e.path(), config.join(dir).join(e.file_name())).unwrap();
            }
        }
    }
    let line = std::fs::read_to_string(config.join("line.toml")).unwrap();
    assert!(line.contains("\ncentre_offset = -2.0\n"), "the shipped map");
    assert!(
        line.contains("\nmisalignment = false\n"),
        "the shipped estimate, off"
    );
    std::fs::write(
        config.join("line.toml"),
        line.replace("\ncentre_offset = -2.0\n", "\ncentre_offset = 0.5\n")
            .replace("\nmisalignment = false\n", "\nmisalignment = true\n"),
    )
    .unwrap();
    for (controller, pickets) in [("imc", true), ("industrial", false)] {
        let work = root.join(controller);
        let v = demo_in(&config, &work, 1, 1800.0, &["--controller", controller]);
        let mut names: Vec<_> = alarms(&v).into_iter().map(|a| a.0).collect();
        names.sort();
        let expected: &[&str] = if pickets {
            &["mapping-misaligned", "picketing"]
        } else {
            &["mapping-misaligned"]
        };
        assert_eq!(names, expected, "{controller}: {:?}", alarms(&v));
        let log = common::strip_ansi(&std::fs::read_to_string(work.join("runtime.err")).unwrap());
        let shift = log
            .lines()
            .find(|l| l.contains("zone map alignment") && l.contains("misaligned=true"))
            .expect("the control task logs the estimate when it raises");
        let value = |key: &str| -> f64 {
            let at = shift.find(key).expect(key) + key.len();
            shift[at..]
                .split(' ')
                .next()
                .and_then(|d| d.parse().ok())
                .expect("a number")
        };
        let (d, se) = (value("shift_lanes="), value("std_error_lanes="));
        eprintln!("FIGURE misaligned map, {controller}: {shift}");
        // The bolts act 2.5 lanes to the left of the model. When it first raises (in the
        // start transient, where the moves are large and the model's other errors too) the
        // estimate has the sign and about the size; settled, the first-order estimate reads
        // that large a shift about 2 lanes (docs/fdd.md).
        assert!(
            (-5.0..-1.0).contains(&d) && se < d.abs(),
            "{controller}: δ̂ {d}, se {se}"
        );
        if pickets {
            let start = log
                .lines()
                .find(|l| l.contains("picketing: the setpoints alternate"))
                .expect("the control task logs where the picketing is");
            eprintln!("FIGURE misaligned map, {controller}: {start}");
            let zone = |key: &str| -> u64 {
                let at = start.find(key).expect(key) + key.len();
                start[at..]
                    .split(|c: char| !c.is_ascii_digit())
                    .next()
                    .and_then(|d| d.parse().ok())
                    .expect("a zone number")
            };
            let (first, last) = (zone("first_zone="), zone("last_zone="));
            assert!(
                last - first + 1 >= 4 && first > 25 && last < 49,
                "zones {first}..={last}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&root);
}
