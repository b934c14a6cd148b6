//! HIL tests of the embedded historian: plant and runtime as separate processes, the history
//! read back through `filmcdctl history` (the control socket) and straight from the SQLite file,
//! and a runtime killed with SIGKILL at random moments that loses at most the traverse being
//! written and never leaves a damaged file.

mod common;

use std::process::Command as Proc;
use std::time::Duration;

use common::*;
use filmcd::ipc::Ipc;
use filmcd::shm::{LaneProfile, topic};
use rand::{Rng, SeedableRng};

fn ctl(hil: &Hil, args: &[&str]) -> (i32, String, String) {
    let out = Proc::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json_lines(s: &str) -> Vec<serde_json::Value> {
    s.lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

fn db(hil: &Hil) -> rusqlite::Connection {
    rusqlite::Connection::open(hil.path("history.sqlite")).unwrap()
}

fn count(c: &rusqlite::Connection, sql: &str) -> i64 {
    c.query_row(sql, [], |r| r.get(0)).unwrap()
}

fn bench(tag: &str) -> Hil {
    let mut hil = Hil::new(tag, 10.0, 50.0);
    // Small pages, so a query of a few seconds already takes several.
    set(&mut hil.rt, "historian.page_rows", 4);
    set(&mut hil.rt, "gauge.stale_timeout_s", 1.0);
    hil.write();
    hil
}

fn wait_rows(hil: &Hil, n: i64, what: &str) {
    wait_for(Duration::from_secs(30), || {
        let c = rusqlite::Connection::open(hil.path("history.sqlite")).ok()?;
        let got: i64 = c
            .query_row("SELECT count(*) FROM traverse", [], |r| r.get(0))
            .ok()?;
        (got >= n).then_some(())
    })
    .unwrap_or_else(|| panic!("{what}: no {n} traverses kept: {}", hil.read("runtime.err")));
}

#[test]
fn traverses_alarms_and_audit_are_kept_and_filmcdctl_pages_through_them() {
    let hil = bench("hist");
    let mut plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    wait_rows(&hil, 6, "start");
    wait_for(Duration::from_secs(10), || {
        (ctl(&hil, &["zones"]).0 == 0).then_some(())
    })
    .expect("socket never served zones");
    // An operator change: audited, and seen in the setpoints kept after it.
    let (code, out, err) = ctl(&hil, &["manual", "3", "--setpoint", "40"]);
    assert_eq!(code, 0, "{out}{err}");
    wait_rows(&hil, 12, "after the change");

    // Stats, every page: each kept traverse once, in order, none missing.
    let (code, out, err) = ctl(
        &hil,
        &["--json", "history", "--from", "-1h", "--what", "stats"],
    );
    assert_eq!(code, 0, "{err}");
    let rows = json_lines(&out);
    let c = db(&hil);
    let in_db = count(&c, "SELECT count(*) FROM traverse");
    assert!(
        rows.len() as i64 >= 12 && rows.len() as i64 <= in_db,
        "{} of {in_db}",
        rows.len()
    );
    let seqs: Vec<i64> = rows.iter().map(|r| r["seq"].as_i64().unwrap()).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "one run, every traverse in order: {seqs:?}"
    );
    let first = &rows[0];
    for key in [
        "mean_um",
        "raw_2sigma_pct",
        "filtered_2sigma_pct",
        "md_2sigma_pct",
        "cd_2sigma_pct",
    ] {
        assert!(
            first[key].as_f64().is_some_and(f64::is_finite),
            "{key}: {first}"
        );
    }
    assert!(first["utc"].as_str().unwrap().ends_with('Z'));

    // The zone the operator set: manual at 40 % in the traverses after the change.
    let (code, out, err) = ctl(
        &hil,
        &[
            "--json",
            "history",
            "--from",
            "-1h",
            "--what",
            "setpoints",
            "--zone",
            "3",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let rows = json_lines(&out);
    let last = rows.last().unwrap();
    assert_eq!(last["mode"], "manual", "{last}");
    assert_eq!(last["manual_pct"], 40.0, "{last}");
    assert!(last["sent_pct"].as_f64().is_some() && last["applied_pct"].as_f64().is_some());
    assert!(
        rows.iter().any(|r| r["mode"] == "auto"),
        "zone 3 was in auto before"
    );

    // The audit trail names the change and who made it.
    let (code, out, err) = ctl(
        &hil,
        &["--json", "history", "--from", "-1h", "--what", "audit"],
    );
    assert_eq!(code, 0, "{err}");
    let audit = json_lines(&out);
    let uid = unsafe { libc::getuid() };
    assert!(
        audit.iter().any(|a| a["change"] == "set-zone-setpoint"
            && a["what"] == "3"
            && a["new"] == "40"
            && a["outcome"] == "applied"
            && a["who"].as_str().unwrap().contains(&uid.to_string())),
        "{audit:?}"
    );

    // Profiles as CSV: every lane a column.
    let (code, out, err) = ctl(
        &hil,
        &[
            "history",
            "--from",
            "-1h",
            "--what",
            "profile",
            "--csv",
            "--max-rows",
            "3",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let mut lines = out.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("utc,utc_ns,run_id,seq,"), "{header}");
    assert!(header.contains(",lane_pct_1,") && header.contains(",lane_pct_245,"));
    assert_eq!(lines.count(), 3);
    let cols = header.split(',').count();
    assert!(out.lines().skip(1).all(|l| l.split(',').count() == cols));

    // An alarm: the plant stops, the gauge goes stale; the journal keeps the raise.
    plant.kill9();
    wait_for(Duration::from_secs(20), || {
        let (_, out, _) = ctl(
            &hil,
            &["--json", "history", "--from", "-1h", "--what", "alarms"],
        );
        out.lines()
            .any(|l| l.contains("\"gauge-stale\"") && l.contains("\"raised\""))
            .then_some(())
    })
    .expect("gauge-stale never reached the alarm journal");
    let (code, out, err) = ctl(&hil, &["ack", "gauge-stale"]);
    assert_eq!(code, 0, "{out}{err}");
    wait_for(Duration::from_secs(10), || {
        let (_, out, _) = ctl(
            &hil,
            &["--json", "history", "--from", "-1h", "--what", "alarms"],
        );
        json_lines(&out)
            .iter()
            .any(|a| {
                a["alarm"] == "gauge-stale" && a["cause"] == "acknowledged" && a["peer_uid"] == uid
            })
            .then_some(())
    })
    .expect("the acknowledgement never reached the alarm journal");

    // Bad requests are refused by name, not served.
    let (code, _, err) = ctl(&hil, &["history", "--from", "yesterday", "--what", "stats"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("from"), "{err}");
    let (code, _, err) = ctl(&hil, &["history", "--from", "-1h", "--what", "bolts"]);
    assert_eq!(code, 1);
    assert!(err.contains("what"), "{err}");
    let (code, _, err) = ctl(
        &hil,
        &[
            "history", "--from", "-1h", "--what", "profile", "--zone", "999",
        ],
    );
    assert_eq!(code, 1);
    assert!(err.contains("out-of-range"), "{err}");
}

/// The last profile sequence the line published, as the test itself reads it.
fn published(sub: &filmcd::ipc::Sub<LaneProfile>, p: &mut LaneProfile) -> u64 {
    sub.latest(p).unwrap();
    p.profiles
}

#[test]
fn kill9_at_random_moments_loses_at_most_the_traverse_being_written() {
    let seed: u64 = std::env::var("FILMCD_KILL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| rand::rng().random());
    eprintln!("kill seed {seed} (FILMCD_KILL_SEED to repeat)");
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let hil = bench("hist-kill");
    let _plant = hil.start_plant(&[]);
    let ipc = Ipc::open(&hil.line_id, "test").unwrap();
    let sub = ipc.subscriber::<LaneProfile>(topic::LANE_PROFILE).unwrap();
    let mut p: Box<LaneProfile> = Box::default();
    let mut kept_before = 0i64;
    for round in 0..5 {
        let mut rt = hil.start_runtime(&["run"], &format!("runtime{round}"));
        wait_rows(&hil, kept_before + 3, "round start");
        // A random moment: in mid-traverse, or just as one completes and is being written.
        std::thread::sleep(Duration::from_millis(rng.random_range(0..1500)));
        let seen = published(&sub, &mut p);
        rt.kill9();
        let c = db(&hil);
        let ok: String = c
            .query_row("PRAGMA integrity_check", [], |r| r.get(0))
            .unwrap();
        assert_eq!(ok, "ok", "round {round}: the file is damaged");
        let run: i64 = count(&c, "SELECT max(run_id) FROM run");
        let (n, lo, hi): (i64, i64, i64) = c
            .query_row(
                "SELECT count(*), min(seq), max(seq) FROM traverse WHERE run_id = ?1",
                [run],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
            )
            .unwrap();
        assert_eq!(n, hi - lo + 1, "round {round}: a gap in the kept traverses");
        assert!(
            hi as u64 + 1 >= seen,
            "round {round}: {seen} published before the kill, only {hi} kept"
        );
        // No torn row: every array has its full length.
        let torn = count(
            &c,
            "SELECT count(*) FROM traverse WHERE length(lane_pct) != 4 * lanes
                OR length(lane_valid) != lanes OR length(zone_pct) != 8 * zones
                OR (sent_pct IS NOT NULL AND length(sent_pct) != 8 * zones)",
        );
        assert_eq!(torn, 0, "round {round}");
        kept_before = count(&c, "SELECT count(*) FROM traverse");
    }
    let c = db(&hil);
    assert_eq!(
        count(&c, "SELECT count(*) FROM run"),
        5,
        "one run per start"
    );
}
