//! FDD benchmark: design time (the modal design of every generator, §6.2 search with the
//! thesis' settings) and residual evaluation per traverse (`FddMonitor::step`, every generator)
//! at 49 zones / 245 lanes and 300 zones / 1500 lanes (`--sweep`: 49, 100, 200, 300 zones, lanes
//! 5 × zones, and the fitted exponents against zones). Evaluation p50/p99 nearest-rank over
//! 2000 traverses (`--samples N`) after 10 warm-up, wall clock and the thread's CPU time.
//!
//! Run: `cargo bench -p filmcd-core --bench fdd -- [--json] [--sweep] [--samples N]` (a table,
//! or one JSON object under `--json`).

use std::hint::black_box;
use std::time::Instant;

use filmcd_bench::{BenchArgs, Percentiles, SWEEP_ZONES, loglog_slope, thread_cpu_s};
use filmcd_core::control::ControlModel;
use filmcd_core::fdd::{DesignSettings, FddMonitor, Target, Threshold, design_modal};
use filmcd_core::model::{ModalModel, ModeSelection};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SAMPLES: usize = 2000;
const USAGE: &str = "fdd [--json] [--sweep] [--samples N]";
/// The design at the shipped 49 zones must take less than this (every generator, one thread).
const DESIGN_BUDGET_49_S: f64 = 60.0;
const WARM_UP: usize = 10;

struct Figures {
    zones: usize,
    lanes: usize,
    modes: usize,
    generators: usize,
    window: usize,
    design_s: f64,
    /// Δ reached by the gauge generator and the worst bolt generator (Eq. 6.28).
    gauge_delta: f64,
    worst_bolt_delta: f64,
    eval_p50_us: f64,
    eval_p99_us: f64,
    /// The thread's CPU time per evaluation, µs: what the step costs, without another process's
    /// time slices.
    eval_cpu: Percentiles,
    samples: usize,
}

fn measure(zones: usize, samples: usize) -> Figures {
    let m = ControlModel {
        zones,
        lanes: 5 * zones,
        ..ControlModel::thesis_49(0.8, 2)
    };
    let modal = match ModalModel::realise(&m, ModeSelection::RelativeGain(1e-3)) {
        Ok(x) => x,
        Err(e) => panic!("model: {e}"),
    };
    let t0 = Instant::now();
    let design = design_modal(&modal, &Target::all(zones), &DesignSettings::default());
    let design_s = t0.elapsed().as_secs_f64();
    let mut design = match design {
        Ok(d) => d,
        Err(e) => panic!("design: {e}"),
    };
    let gens = design.generators().len();
    let delta = |gauge: bool| {
        design
            .generators()
            .iter()
            .filter(|g| matches!(g.target, Target::Gauge) == gauge)
            .map(|g| g.delta)
            .fold(0.0, f64::max)
    };
    let (gauge_delta, worst_bolt_delta) = (delta(true), delta(false));
    let th = vec![
        Threshold {
            centre: 0.0,
            limit: 1.0
        };
        gens
    ];
    if let Err(e) = design.set_thresholds(&th) {
        panic!("thresholds: {e}");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let traverses: Vec<(Vec<f64>, Vec<f64>)> = (0..samples + WARM_UP)
        .map(|_| {
            let y = (0..m.lanes).map(|_| rng.random_range(-1.0..1.0)).collect();
            let u = (0..m.zones).map(|_| rng.random_range(-5.0..5.0)).collect();
            (y, u)
        })
        .collect();
    let mut mon = FddMonitor::new(&design);
    let (mut wall, mut cpu) = (Vec::with_capacity(samples), Vec::with_capacity(samples));
    for (k, (y, u)) in traverses.iter().enumerate() {
        let (t, c) = (Instant::now(), thread_cpu_s());
        let r = mon.step(black_box(y), black_box(u));
        let (dt, dc) = (t.elapsed().as_secs_f64(), thread_cpu_s() - c);
        black_box(&r.ok().map(|r| r.isolated));
        if k >= WARM_UP {
            wall.push(dt * 1e6);
            cpu.push(dc * 1e6);
        }
    }
    let us = Percentiles::of(&wall);
    Figures {
        zones,
        lanes: m.lanes,
        modes: modal.modes().len(),
        generators: gens,
        window: design.window(),
        design_s,
        gauge_delta,
        worst_bolt_delta,
        eval_p50_us: us.p50,
        eval_p99_us: us.p99,
        eval_cpu: Percentiles::of(&cpu),
        samples,
    }
}

fn main() {
    let args = BenchArgs::from_env(USAGE, true);
    let samples = args.samples.unwrap_or(SAMPLES);
    let sizes: &[usize] = if args.sweep { &SWEEP_ZONES } else { &[49, 300] };
    let figures: Vec<Figures> = sizes.iter().map(|&z| measure(z, samples)).collect();
    let within_budget = figures
        .iter()
        .all(|f| f.zones != 49 || f.design_s < DESIGN_BUDGET_49_S);
    let x: Vec<f64> = figures.iter().map(|f| f.zones as f64).collect();
    let slope =
        |y: &dyn Fn(&Figures) -> f64| loglog_slope(&x, &figures.iter().map(y).collect::<Vec<_>>());
    let exponents = serde_json::json!({
        "eval_cpu_p50": slope(&|f| f.eval_cpu.p50),
        "eval_p50": slope(&|f| f.eval_p50_us),
        "design": slope(&|f| f.design_s),
    });
    if args.json {
        let sizes: Vec<serde_json::Value> = figures
            .iter()
            .map(|f| {
                serde_json::json!({
                    "zones": f.zones,
                    "lanes": f.lanes,
                    "modes": f.modes,
                    "generators": f.generators,
                    "window": f.window,
                    "design_s": f.design_s,
                    "gauge_delta": f.gauge_delta,
                    "worst_bolt_delta": f.worst_bolt_delta,
                    "eval_p50_us": f.eval_p50_us,
                    "eval_p99_us": f.eval_p99_us,
                    "eval_cpu_us": { "p50": f.eval_cpu.p50, "p99": f.eval_cpu.p99, "max": f.eval_cpu.max },
                    "eval_samples": f.samples,
                })
            })
            .collect();
        let mut report = serde_json::json!({
            "bench": "fdd",
            "unit": "us",
            "design_budget_49_s": DESIGN_BUDGET_49_S,
            "design_within_budget": within_budget,
            "statistic": "nearest-rank p50/p99 over the evaluations of one run",
            "sizes": sizes,
        });
        if args.sweep {
            report["exponent_vs_zones"] = exponents;
        }
        println!("{report}");
    } else {
        print_table(&figures);
        if args.sweep {
            println!("cost growth, log-log least squares against zones: {exponents}");
        }
    }
    if !within_budget {
        eprintln!("the design at 49 zones took longer than {DESIGN_BUDGET_49_S} s");
        std::process::exit(1);
    }
}

fn print_table(figures: &[Figures]) {
    println!(
        "{:>6} {:>6} {:>6} {:>5} {:>7} {:>10} {:>9} {:>9} {:>12} {:>12} {:>12}",
        "zones",
        "lanes",
        "modes",
        "s",
        "gens",
        "design s",
        "Δ gauge",
        "Δ bolts",
        "eval p50 µs",
        "eval p99 µs",
        "cpu p50 µs"
    );
    for f in figures {
        println!(
            "{:>6} {:>6} {:>6} {:>5} {:>7} {:>10.3} {:>9.4} {:>9.4} {:>12.1} {:>12.1} {:>12.1}",
            f.zones,
            f.lanes,
            f.modes,
            f.window,
            f.generators,
            f.design_s,
            f.gauge_delta,
            f.worst_bolt_delta,
            f.eval_p50_us,
            f.eval_p99_us,
            f.eval_cpu.p50
        );
    }
}
