//! What keeping a traverse costs the historian's writer thread (src/historian/), and how fast
//! the database grows: one transaction per traverse (as the runtime writes them) of a full row
//! — lane profile, zone profile, statistics, setpoints sent/applied/manual/targets, modes — at
//! 245 lanes × 49 zones and 1500 lanes × 300 zones, into a WAL file on the local disk.
//!
//! Rows: write time per traverse (p50, p99, max), bytes per traverse (pages in use / rows), and
//! growth per day at one traverse every `--traverse-s` seconds.
//!
//! Run: `cargo bench -p filmcd --bench historian_write -- --traverses 2000 --traverse-s 10`
//! (`--json`: one JSON object of the figures on stdout, the table on stderr).

#![allow(clippy::needless_range_loop)] // lane and zone indices are the domain here

use std::time::Instant;

use clap::Parser;
use filmcd::historian::{Row, Store, TraverseRow};
use filmcd::shm::{LaneProfile, Setpoints, WriterStatus};
use filmcd_bench::{quantile, sorted_us};

#[derive(clap::Parser)]
struct Args {
    /// Traverses written per shape.
    #[arg(long, default_value_t = 2_000, value_parser = clap::value_parser!(u64).range(10..))]
    traverses: u64,
    /// Seconds per traverse for the growth per day.
    #[arg(long, default_value_t = 10.0)]
    traverse_s: f64,
    /// One JSON object of the figures on stdout (the table goes to stderr).
    #[arg(long)]
    json: bool,
    /// Passed by `cargo bench` to benches without the libtest harness.
    #[arg(long, hide = true)]
    bench: bool,
}

fn row(i: u64, lanes: usize, zones: usize) -> Row {
    let mut p: Box<LaneProfile> = Box::default();
    p.profiles = i;
    p.completed_utc_ns = 1_797_000_000_000_000_000 + i * 10_000_000_000;
    p.lanes = lanes as u32;
    p.zones = zones as u32;
    p.valid = 1;
    for l in 0..lanes {
        // Values that do not compress to nothing: a measured profile's noise.
        p.lane_pct[l] = ((i * 7919 + l as u64 * 104_729) % 1000) as f64 / 997.0 - 0.5;
        p.lane_valid[l] = 1;
    }
    let mut w: Box<WriterStatus> = Box::default();
    w.zones = zones as u32;
    w.started = 1;
    let mut s: Box<Setpoints> = Box::default();
    s.zones = zones as u32;
    s.initialised = 1;
    for z in 0..zones {
        w.sent_pct[z] = 50.0 + ((i + z as u64) % 13) as f64 / 7.0;
        w.applied_pct[z] = w.sent_pct[z] - 0.01;
        s.target_pct[z] = w.sent_pct[z] + 0.02;
        p.zone_pct[z] = p.lane_pct[z % lanes];
    }
    Row::Traverse(Box::new(TraverseRow::from_payloads(
        &p,
        Some(&w),
        Some(&s),
        0,
    )))
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let dir = std::env::temp_dir().join(format!("filmcd-historian-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let say = |line: String| {
        if a.json {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
    };
    say(format!(
        "{:>12}  {:>9} {:>9} {:>9}  {:>10}  {:>12}",
        "lanes×zones", "p50 µs", "p99 µs", "max µs", "B/traverse", "MB/day"
    ));
    let mut shapes = Vec::new();
    for (lanes, zones) in [(245, 49), (1500, 300)] {
        let path = dir.join(format!("h-{lanes}.sqlite"));
        let mut store = Store::open(&path, "bench", 1)?;
        let rows: Vec<Row> = (1..=a.traverses).map(|i| row(i, lanes, zones)).collect();
        let mut ns = Vec::with_capacity(rows.len());
        for r in rows {
            let t = Instant::now();
            store.write(std::slice::from_ref(&r))?;
            ns.push(t.elapsed().as_nanos() as u64);
        }
        let us = sorted_us(&ns);
        let per = store.used_bytes()? as f64 / a.traverses as f64;
        let per_day = 86_400.0 / a.traverse_s * per / 1e6;
        let (p50, p99, max) = (quantile(&us, 0.5), quantile(&us, 0.99), quantile(&us, 1.0));
        say(format!(
            "{:>12}  {p50:>9.0} {p99:>9.0} {max:>9.0}  {per:>10.0}  {per_day:>12.1}",
            format!("{lanes}×{zones}"),
        ));
        shapes.push(serde_json::json!({
            "lanes": lanes, "zones": zones, "traverses": a.traverses,
            "write_us": { "p50": p50, "p99": p99, "max": max },
            "bytes_per_traverse": per, "mb_per_day": per_day,
        }));
    }
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "historian_write",
                "traverse_s": a.traverse_s,
                "statistic": "nearest-rank percentiles of one transaction per traverse, one run",
                "shapes": shapes,
            })
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
