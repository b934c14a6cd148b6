//! LaneMapper benchmark: mapping time per traverse at 49 zones / 245 lanes and 300 / 1500
//! (`--sweep`: 49, 100, 200, 300 zones, lanes 5 × zones, and the fitted exponent of the p50
//! against zones), and the CD 2σ left by a ±2 % MD sinusoid of period 0.5–3 traverse times (the
//! aliasing region).
//!
//! `cargo bench -p filmcd-core --bench lanemap -- [--json] [--sweep] [--samples N] [--reps R]`
//!
//! Statistic, fixed before measuring: one sample is the time to push every sample of one
//! traverse (the push that opens it also completes the one before); R repetitions (default 5)
//! of N traverses (default 1000) each, the median over repetitions of each one's nearest-rank
//! p50 and p99, with the pooled percentiles beside it (`filmcd_bench::Repeated`), and the
//! thread's CPU time per traverse likewise.

use filmcd_bench::{BenchArgs, Repeated, SWEEP_ZONES, loglog_slope, thread_cpu_s};
use filmcd_core::lanemap::{LaneMapConfig, LaneMapConfigRaw, LaneMapper, PushOutcome};
use filmcd_core::wire::gauge::{Direction, GaugeSample, SampleFlags};
use std::hint::black_box;
use std::time::Instant;

const WIDTH: f64 = 4000.0;
const MARGIN: f64 = 100.0;
const SPEED_MM_S: f64 = 250.0;
const RATE_HZ: f64 = 200.0;
const DWELL_S: f64 = 1.0;

fn cycle_s() -> f64 {
    (WIDTH + 2.0 * MARGIN) / SPEED_MM_S + DWELL_S
}

/// Zigzag samples of traverse `k` (the emulator's geometry, without spot or noise).
fn traverse(k: u32, md_amp: f64, md_period_s: f64, phase: f64) -> Vec<GaugeSample> {
    let travel = WIDTH + 2.0 * MARGIN;
    let n = (travel / SPEED_MM_S * RATE_HZ) as u32;
    let dir = if k.is_multiple_of(2) {
        Direction::Forward
    } else {
        Direction::Reverse
    };
    (0..n)
        .map(|i| {
            let t = f64::from(k) * cycle_s() + f64::from(i) / RATE_HZ;
            let run = f64::from(i) / RATE_HZ * SPEED_MM_S;
            let pos = if dir == Direction::Forward {
                run
            } else {
                travel - run
            };
            let cd = pos - MARGIN;
            let on = (0.0..=WIDTH).contains(&cd);
            let md = md_amp * (std::f64::consts::TAU * t / md_period_s + phase).sin();
            let v = if on {
                50.0 * (1.0 + 0.01 * (cd / 400.0).sin()) * (1.0 + md)
            } else {
                0.0
            };
            GaugeSample {
                traverse: k,
                direction: dir,
                seq: i,
                cd_mm: pos as f32,
                timestamp_us: (t * 1e6) as u64,
                value_um: v as f32,
                flags: if on {
                    SampleFlags::NONE
                } else {
                    SampleFlags::NO_SHEET
                },
            }
        })
        .collect()
}

fn config(lanes: usize, zones: usize) -> LaneMapConfig {
    let raw = LaneMapConfigRaw {
        lanes,
        zones,
        ..Default::default()
    };
    match LaneMapConfig::from_raw(&raw) {
        Ok(c) => c,
        Err(e) => panic!("bench config: {e}"),
    }
}

/// Per-traverse mapping times, µs, of `reps` runs of `count` traverses each: wall and the
/// thread's CPU time.
fn time_per_traverse(
    lanes: usize,
    zones: usize,
    reps: usize,
    count: usize,
) -> (Repeated, Repeated) {
    let cfg = config(lanes, zones);
    let traverses: Vec<Vec<GaugeSample>> = (0..40)
        .map(|k| traverse(k, 0.01, 5.0 * cycle_s(), 0.0))
        .collect();
    let (wall, cpu): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (0..reps)
        .map(|_| {
            let mut m = LaneMapper::new(&cfg);
            // Warm-up traverse, then one timing per traverse, cycling through the 40 with
            // increasing traverse numbers.
            for s in &traverses[0] {
                m.push(s);
            }
            let (mut times, mut cpu) = (Vec::with_capacity(count), Vec::with_capacity(count));
            let mut completed = 0;
            for k in 1..=count {
                let t = &traverses[1 + (k - 1) % (traverses.len() - 1)];
                let (start, c0) = (Instant::now(), thread_cpu_s());
                for s in t {
                    let s = GaugeSample {
                        traverse: k as u32,
                        ..*s
                    };
                    if m.push(black_box(&s)) == PushOutcome::Completed {
                        completed += 1;
                    }
                }
                times.push(start.elapsed().as_secs_f64() * 1e6);
                cpu.push((thread_cpu_s() - c0) * 1e6);
            }
            black_box(m.profile());
            assert_eq!(
                completed, count,
                "every timed traverse completes the one before"
            );
            (times, cpu)
        })
        .unzip();
    (Repeated::of(&wall), Repeated::of(&cpu))
}

fn aliasing_table(args: &BenchArgs) -> Vec<serde_json::Value> {
    let cfg = config(245, 49);
    args.say(
        "\nCD 2σ after 20 traverses, flat CD + ±2 % MD sinusoid, default filter (α 0.7, tilt α 0.8), worst of 8 phases",
    );
    args.say(format!(
        "{:>24} {:>18} {:>20}",
        "period (traverse times)", "raw CD 2σ (%)", "filtered CD 2σ (%)"
    ));
    let mut rows = Vec::new();
    for period in [
        0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0, 6.0, 10.0,
    ] {
        let (mut raw, mut filt) = (0.0f64, 0.0f64);
        for ph in 0..8 {
            let phase = f64::from(ph) * std::f64::consts::TAU / 8.0;
            let mut m = LaneMapper::new(&cfg);
            let mut flat = LaneMapper::new(&cfg);
            for k in 0..21 {
                for s in traverse(k, 0.02, period * cycle_s(), phase) {
                    m.push(&s);
                }
                for s in traverse(k, 0.0, 1.0, 0.0) {
                    flat.push(&s);
                }
            }
            // Subtract the CD profile the sheet really has, leaving what the MD sinusoid added.
            let (p, c) = (m.profile(), flat.profile());
            let two_sigma = |a: &[f64], b: &[f64]| {
                let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
                let mean = d.iter().sum::<f64>() / d.len() as f64;
                2.0 * (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64).sqrt()
            };
            raw = raw.max(two_sigma(&p.lane_raw_pct, &c.lane_raw_pct));
            filt = filt.max(two_sigma(&p.lane_pct, &c.lane_pct));
        }
        args.say(format!("{period:>24.2} {raw:>18.3} {filt:>20.3}"));
        rows.push(serde_json::json!({
            "period_traverses": period,
            "raw_two_sigma_pct": raw,
            "filtered_two_sigma_pct": filt,
        }));
    }
    rows
}

const USAGE: &str = "lanemap [--json] [--sweep] [--samples N] [--reps R]";

fn main() {
    let args = BenchArgs::from_env(USAGE, true);
    if args.pace_ms.is_some() {
        eprintln!("--pace-ms is not used by this bench");
        std::process::exit(2);
    }
    let (reps, count) = (args.reps.unwrap_or(5), args.samples.unwrap_or(1000));
    let sizes: &[usize] = if args.sweep { &SWEEP_ZONES } else { &[49, 300] };
    args.say(format!(
        "{reps} repetitions x {count} traverses; p50/p99: median over repetitions of each one's \
         nearest-rank percentile; pooled: all traverses together; µs per traverse"
    ));
    args.say(format!(
        "{:>6} {:>6} {:>8} {:>8} {:>8} {:>10} {:>10} {:>8} {:>8} {:>8}",
        "zones",
        "lanes",
        "samples",
        "p50",
        "p99",
        "pooled p50",
        "pooled p99",
        "max",
        "cpu p50",
        "cpu p99"
    ));
    let (mut rows, mut p50s) = (Vec::new(), Vec::new());
    for &zones in sizes {
        let lanes = 5 * zones;
        let (r, cpu) = time_per_traverse(lanes, zones, reps, count);
        args.say(format!(
            "{zones:>6} {lanes:>6} {:>8} {:>8.1} {:>8.1} {:>10.1} {:>10.1} {:>8.1} {:>8.1} {:>8.1}",
            traverse(0, 0.0, 1.0, 0.0).len(),
            r.p50,
            r.p99,
            r.pooled.p50,
            r.pooled.p99,
            r.pooled.max,
            cpu.p50,
            cpu.p99
        ));
        p50s.push(r.p50);
        rows.push(serde_json::json!({
            "zones": zones,
            "lanes": lanes,
            "p50": r.p50,
            "p99": r.p99,
            "pooled": {
                "samples": r.pooled.samples,
                "p50": r.pooled.p50,
                "p99": r.pooled.p99,
                "max": r.pooled.max,
            },
            "per_rep_p99": r.reps.iter().map(|p| p.p99).collect::<Vec<_>>(),
            "cpu": { "p50": cpu.p50, "p99": cpu.p99, "max": cpu.pooled.max },
        }));
    }
    let mut report = serde_json::json!({
        "bench": "lanemap",
        "unit": "us",
        "reps": reps,
        "samples_per_rep": count,
        "gauge_samples_per_traverse": traverse(0, 0.0, 1.0, 0.0).len(),
        "statistic": "median over repetitions of nearest-rank p50/p99 per traverse; pooled beside",
        "sizes": rows,
    });
    if args.sweep {
        let x: Vec<f64> = sizes.iter().map(|&z| z as f64).collect();
        let e = loglog_slope(&x, &p50s);
        args.say(format!(
            "cost growth, log-log least squares of p50 against zones: {e:.2}"
        ));
        report["exponent_p50_vs_zones"] = serde_json::json!(e);
    }
    report["aliasing"] = serde_json::json!(aliasing_table(&args));
    if args.json {
        println!("{report}");
    }
}
