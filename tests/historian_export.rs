//! `filmcd export` read back by an independent Parquet reader: pyarrow from PyPI, installed by
//! this test into a venv under target/. Where it cannot be installed the test says SKIPPED with
//! the reason.

#![allow(clippy::needless_range_loop)] // lane and zone indices are the domain here

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use filmcd::historian::{self, Row, TraverseRow};
use filmcd::shm::{LaneProfile, Setpoints, WriterStatus};

const LANES: usize = 245;
const ZONES: usize = 49;
/// December 2026, UTC ns.
const T0: u64 = 1_797_500_000_000_000_000;

fn dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("export-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Traverse `i`: lane l at `i + l/1000` %, zone z sent at `50 + z/10` %; the first two come
/// before the writer started (no setpoints kept for them).
fn traverse(i: u64) -> Row {
    let mut p: Box<LaneProfile> = Box::default();
    p.profiles = i;
    p.traverse = 1000 + i;
    p.completed_utc_ns = T0 + i * 10_000_000_000;
    p.lanes = LANES as u32;
    p.zones = ZONES as u32;
    p.valid = 1;
    p.direction = (i % 2) as u8;
    p.stats.raw_2sigma_pct = 1.0 + i as f64 / 100.0;
    for l in 0..LANES {
        p.lane_pct[l] = i as f64 + l as f64 / 1000.0;
        p.lane_valid[l] = 1;
    }
    let mut w: Box<WriterStatus> = Box::default();
    w.zones = ZONES as u32;
    w.started = u8::from(i > 2);
    for z in 0..ZONES {
        w.sent_pct[z] = 50.0 + z as f64 / 10.0;
        w.applied_pct[z] = w.sent_pct[z] - 0.5;
    }
    let mut s: Box<Setpoints> = Box::default();
    s.zones = ZONES as u32;
    s.initialised = 1;
    s.controller = 1;
    Row::Traverse(Box::new(TraverseRow::from_payloads(
        &p,
        Some(&w),
        Some(&s),
        0,
    )))
}

/// A python with pyarrow: FILMCD_PYARROW_PYTHON, or a venv under target/ made here.
fn pyarrow() -> Result<PathBuf, String> {
    common::python_venv(
        "FILMCD_PYARROW_PYTHON",
        "pyarrow-venv",
        "import pyarrow.parquet",
        &["pyarrow"],
    )
}

const CHECK: &str = r#"
import json, sys
import pyarrow.parquet as pq
t = pq.read_table(sys.argv[1])
s = t.schema
out = {
    "rows": t.num_rows,
    "lane_type": str(s.field("lane_pct").type),
    "sent_type": str(s.field("sent_pct").type),
    "utc_type": str(s.field("utc").type),
    "seq": t.column("seq").to_pylist(),
    "lane_pct_row4": t.column("lane_pct")[4].as_py(),
    "sent_row0": t.column("sent_pct")[0].as_py(),
    "sent_row4": t.column("sent_pct")[4].as_py(),
    "utc_row1_ns": t.column("utc").cast("int64")[1].as_py(),
    "controller": t.column("controller").to_pylist()[:2],
    "raw_2sigma_pct": t.column("raw_2sigma_pct").to_pylist()[:2],
}
print(json.dumps(out))
"#;

#[test]
fn pyarrow_reads_the_exported_traverses_as_written() {
    let d = dir("pyarrow");
    let db = d.join("history.sqlite");
    let rows: Vec<Row> = (1..=2000).map(traverse).collect();
    historian::append(&db, "line-x", 7, &rows).unwrap();
    let out = d.join("traverses.parquet");
    // From traverse 2 to traverse 1500, by RFC 3339 times, through the binary.
    let from = historian::time::rfc3339(T0 + 2 * 10_000_000_000);
    let to = historian::time::rfc3339(T0 + 1500 * 10_000_000_000);
    let run = Command::new(env!("CARGO_BIN_EXE_filmcd"))
        .args(["export", "--db"])
        .arg(&db)
        .args(["--from", &from, "--to", &to, "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        said.contains("exported 1499 traverses (245 lanes, 49 zones)"),
        "{said}"
    );

    let py = match pyarrow() {
        Ok(p) => p,
        Err(why) => {
            eprintln!("SKIPPED pyarrow check of the Parquet export: {why}");
            return;
        }
    };
    let res = Command::new(&py)
        .args(["-c", CHECK])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&res.stdout).unwrap();
    assert_eq!(v["rows"], 1499);
    assert_eq!(v["lane_type"], "fixed_size_list<item: float not null>[245]");
    assert_eq!(v["sent_type"], "fixed_size_list<item: double not null>[49]");
    assert_eq!(v["utc_type"], "timestamp[ns, tz=UTC]");
    let seq: Vec<u64> = serde_json::from_value(v["seq"].clone()).unwrap();
    assert_eq!(
        seq,
        (2..=1500).collect::<Vec<_>>(),
        "every traverse, in order"
    );
    // Traverse 6: lane l at 6 + l/1000 (as f32).
    let lanes: Vec<f64> = serde_json::from_value(v["lane_pct_row4"].clone()).unwrap();
    assert_eq!(lanes.len(), LANES);
    for (l, x) in lanes.iter().enumerate() {
        assert_eq!(*x as f32, (6.0 + l as f64 / 1000.0) as f32, "lane {l}");
    }
    // Traverse 2 came before the writer started: no setpoints (null), not zeros; traverse
    // 6's zone 11 was sent at 51 %.
    assert!(v["sent_row0"].is_null(), "{}", v["sent_row0"]);
    assert_eq!(v["sent_row4"][10], 51.0);
    assert_eq!(v["utc_row1_ns"], T0 + 3 * 10_000_000_000);
    assert_eq!(v["controller"], serde_json::json!(["imc", "imc"]));
    let raw: Vec<f64> = serde_json::from_value(v["raw_2sigma_pct"].clone()).unwrap();
    assert_eq!(
        raw,
        [1.0 + 2.0 / 100.0, 1.0 + 3.0 / 100.0],
        "f64 exactly as kept"
    );
}

#[test]
fn export_refuses_a_window_across_two_line_shapes_and_an_unknown_file() {
    let d = dir("shapes");
    let db = d.join("history.sqlite");
    historian::append(&db, "l", 1, &[traverse(1)]).unwrap();
    let mut p: Box<LaneProfile> = Box::default();
    p.profiles = 1;
    p.completed_utc_ns = T0 + 50_000_000_000;
    p.lanes = 100;
    p.zones = 20;
    let other = Row::Traverse(Box::new(TraverseRow::from_payloads(&p, None, None, 0)));
    historian::append(&db, "l", 2, &[other]).unwrap();
    let e = historian::export::export(&db, 0, u64::MAX, &d.join("x.parquet")).unwrap_err();
    assert!(e.to_string().contains("more than one line shape"), "{e}");
    // Either shape alone exports.
    let one = historian::export::export(&db, 0, T0 + 20_000_000_000, &d.join("a.parquet")).unwrap();
    assert_eq!((one.rows, one.lanes, one.zones), (1, LANES, ZONES));
    let run = Command::new(env!("CARGO_BIN_EXE_filmcd"))
        .args(["export", "--db"])
        .arg(d.join("missing.sqlite"))
        .args(["--out"])
        .arg(d.join("y.parquet"))
        .output()
        .unwrap();
    assert_eq!(
        run.status.code(),
        Some(2),
        "an unreadable database is bad input"
    );
}
