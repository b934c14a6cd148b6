//! Cycle start latency with and without 50 HMI viewers: the plant and the runtime as processes,
//! each run a fresh runtime, runs alternating between no viewers and 50 browsers-worth of live
//! streams (each reading every frame) plus a `/api/frame` poll a second per viewer.
//!
//! Statistic chosen before measuring: the runtime's own p99 of cycle start latency over a run
//! (its HDR histogram, 2 significant digits); reported as the median over the runs of each
//! setting, with every run's figure and the pooled p99 bucket bound (from the runs' summed
//! fixed buckets, `filmcd_cycle_start_latency_seconds`) beside it.
//!
//! `cargo bench --bench hmi_viewers -- [--runs N] [--seconds S] [--viewers V] [--json]`

#[path = "../tests/common/mod.rs"]
mod common;
#[path = "../tests/hmi_common/mod.rs"]
mod hmi_common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use common::*;
use hmi_common::*;
use serde_json::{Value, json};

struct Args {
    runs: usize,
    seconds: f64,
    viewers: usize,
    json: bool,
}

fn args() -> Args {
    let mut a = Args {
        runs: 3,
        seconds: 30.0,
        viewers: 50,
        json: false,
    };
    let v: Vec<String> = std::env::args().collect();
    let mut i = 1;
    while i < v.len() {
        let next = || v.get(i + 1).cloned().unwrap_or_default();
        match v[i].as_str() {
            "--runs" => a.runs = next().parse().unwrap_or(a.runs),
            "--seconds" => a.seconds = next().parse().unwrap_or(a.seconds),
            "--viewers" => a.viewers = next().parse().unwrap_or(a.viewers),
            "--json" => {
                a.json = true;
                i -= 1;
            }
            _ => {
                i -= 1;
            }
        }
        i += 2;
    }
    a
}

/// One viewer: a live stream read to the end, and a frame poll a second.
fn viewer(base: String, cookie: String, stop: Arc<AtomicBool>, bytes: Arc<AtomicU64>) {
    let addr = base.trim_start_matches("http://").to_string();
    let Ok(mut s) = TcpStream::connect(&addr) else {
        return;
    };
    let _ = s.set_read_timeout(Some(Duration::from_millis(500)));
    let _ = write!(
        s,
        "GET /api/events HTTP/1.1\r\nHost: {addr}\r\nCookie: {cookie}\r\n\r\n"
    );
    let mut poll = Http::new(&base);
    poll.cookie = Some(cookie);
    let mut buf = vec![0u8; 64 * 1024];
    let mut last_poll = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if let Ok(n) = s.read(&mut buf) {
            if n == 0 {
                return;
            }
            bytes.fetch_add(n as u64, Ordering::Relaxed);
        }
        if last_poll.elapsed() > Duration::from_secs(1) {
            let _ = poll.get("/api/frame");
            last_poll = Instant::now();
        }
    }
}

struct RunFigures {
    p99_us: f64,
    buckets: Vec<u64>,
    stream_mib: f64,
}

fn one_run(viewers: usize, seconds: f64) -> RunFigures {
    let mut hil = Hil::new("hmibench", 10.0, 10.0);
    let base = enable_hmi(&mut hil);
    let _plant = hil.start_plant(&[]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    wait_ready(&hil, &base);
    let stop = Arc::new(AtomicBool::new(false));
    let bytes = Arc::new(AtomicU64::new(0));
    let mut v = Http::new(&base);
    v.login(VIEWER.0, VIEWER.1);
    let cookie = v.cookie.clone().unwrap_or_default();
    let threads: Vec<_> = (0..viewers)
        .map(|_| {
            let (b, c, s, n) = (base.clone(), cookie.clone(), stop.clone(), bytes.clone());
            std::thread::spawn(move || viewer(b, c, s, n))
        })
        .collect();
    std::thread::sleep(Duration::from_secs_f64(seconds));
    let (_, stats) = ctl_stats(&hil);
    let metrics = Http::new(&base).get("/metrics").1;
    stop.store(true, Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    RunFigures {
        p99_us: stats["cycle_start_latency"]["p99_us"]
            .as_f64()
            .unwrap_or(f64::NAN),
        buckets: buckets(&metrics),
        stream_mib: bytes.load(Ordering::Relaxed) as f64 / (1024.0 * 1024.0),
    }
}

fn ctl_stats(hil: &Hil) -> (i32, Value) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .args(["--json", "stats"])
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        serde_json::from_slice(&out.stdout).unwrap_or(Value::Null),
    )
}

/// The cumulative bucket counts of `filmcd_cycle_start_latency_seconds`.
fn buckets(text: &str) -> Vec<u64> {
    text.lines()
        .filter(|l| l.starts_with("filmcd_cycle_start_latency_seconds_bucket"))
        .filter_map(|l| l.rsplit(' ').next()?.parse().ok())
        .collect()
}

fn bounds(text_bounds: usize) -> Vec<String> {
    let mut b: Vec<String> = filmcd::shm::TIMING_BUCKET_BOUNDS_NS
        .iter()
        .map(|n| format!("{}", *n as f64 / 1e3))
        .collect();
    b.push("+Inf".into());
    b.truncate(text_bounds);
    b
}

/// The bucket bound (µs) at or below which 99 % of the pooled samples lie.
fn pooled_p99_bound(runs: &[RunFigures]) -> String {
    let n = runs.iter().map(|r| r.buckets.len()).min().unwrap_or(0);
    let sum: Vec<u64> = (0..n)
        .map(|i| runs.iter().map(|r| r.buckets[i]).sum())
        .collect();
    let total = sum.last().copied().unwrap_or(0);
    let b = bounds(n);
    sum.iter()
        .position(|&c| c as f64 >= 0.99 * total as f64)
        .map_or("–".into(), |i| b[i].clone())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

fn main() {
    let a = args();
    let mut without = Vec::new();
    let mut with = Vec::new();
    for r in 0..a.runs {
        // Alternate the order, so a slow spell of the machine does not favour one setting.
        let order = if r % 2 == 0 {
            [0, a.viewers]
        } else {
            [a.viewers, 0]
        };
        for n in order {
            let f = one_run(n, a.seconds);
            if !a.json {
                eprintln!(
                    "run {r}: {n:>3} viewers: cycle start p99 {:.1} µs, streamed {:.1} MiB",
                    f.p99_us, f.stream_mib
                );
            }
            if n == 0 {
                without.push(f);
            } else {
                with.push(f);
            }
        }
    }
    let fig = |v: &[RunFigures]| {
        json!({
            "runs_p99_us": v.iter().map(|f| f.p99_us).collect::<Vec<_>>(),
            "median_p99_us": median(v.iter().map(|f| f.p99_us).collect()),
            "pooled_p99_bucket_us": pooled_p99_bound(v),
            "streamed_mib": v.iter().map(|f| f.stream_mib).collect::<Vec<_>>(),
        })
    };
    let out = json!({
        "bench": "hmi_viewers", "viewers": a.viewers, "seconds_per_run": a.seconds,
        "runs": a.runs, "without": fig(&without), "with": fig(&with),
    });
    println!(
        "{}",
        if a.json {
            out.to_string()
        } else {
            serde_json::to_string_pretty(&out).unwrap_or_default()
        }
    );
}
