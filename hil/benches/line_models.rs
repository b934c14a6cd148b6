//! Simulated process seconds per wall second of the line models, one core, and the cost of one
//! 1 s process step. Default: the die-response line at 49 × 245 and the first-principles line
//! at 10 × 10, 49 × 245 and 300 × 1500; `--sweep`: the first-principles line at 49, 100, 200 and
//! 300 zones (lanes 5 × zones) and the fitted exponent of its step cost against zones.
//!
//! Run: `cargo bench -p filmcd-plant --bench line_models -- [--json] [--sweep] [--samples N]`.
//! Statistic: each size steps for `N` (default 300) timed 1 s steps after 10 warm-up; the figure
//! is the nearest-rank p50 of the thread's CPU time per step (what the step costs, without
//! another process's time slices), the wall-clock p50 and p99 beside it, and process s per wall
//! s over the whole run.

use std::time::Instant;

use filmcd_bench::{BenchArgs, Percentiles, SWEEP_ZONES, loglog_slope, thread_cpu_s};
use filmcd_plant::line::fp::{FirstPrinciplesLine, FpParams};
use filmcd_plant::line::{DieResponseLine, DieResponseParams, LineModel};

const USAGE: &str = "line_models [--json] [--sweep] [--samples N]";
const STEPS: usize = 300;
const WARM_UP: usize = 10;

/// One model's figures: per-step wall and CPU times (ms) and the speed over the run.
struct Figures {
    model: &'static str,
    zones: usize,
    lanes: usize,
    wall_ms: Percentiles,
    cpu_ms: Percentiles,
    process_s_per_wall_s: f64,
}

/// Steps `line` in 1 s process steps, `steps` of them timed.
fn measure(model: &'static str, line: &mut dyn LineModel, steps: usize) -> Figures {
    let applied: Vec<f64> = (0..line.zones()).map(|n| 45.0 + (n % 10) as f64).collect();
    let (mut wall, mut cpu) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    let mut run_s = 0.0;
    for k in 0..steps + WARM_UP {
        let (t, c) = (Instant::now(), thread_cpu_s());
        line.step(1.0, &applied).expect("bench inputs are valid");
        let (dt, dc) = (t.elapsed().as_secs_f64(), thread_cpu_s() - c);
        if k >= WARM_UP {
            wall.push(dt * 1e3);
            cpu.push(dc * 1e3);
            run_s += dt;
        }
    }
    Figures {
        model,
        zones: line.zones(),
        lanes: line.lanes(),
        wall_ms: Percentiles::of(&wall),
        cpu_ms: Percentiles::of(&cpu),
        process_s_per_wall_s: steps as f64 / run_s,
    }
}

fn first_principles(zones: usize, lanes: usize, steps: usize) -> Figures {
    let mut fp =
        FirstPrinciplesLine::new(FpParams::sc1(zones, lanes), 0.3, 1).expect("preset builds");
    measure("first-principles", &mut fp, steps)
}

fn main() {
    let args = BenchArgs::from_env(USAGE, true);
    let steps = args.samples.unwrap_or(STEPS);
    let mut figures = Vec::new();
    if args.sweep {
        for z in SWEEP_ZONES {
            figures.push(first_principles(z, 5 * z, steps));
        }
    } else {
        let mut dr = DieResponseLine::new(DieResponseParams::thesis_49());
        // The die-response step is microseconds: time many more of them.
        figures.push(measure("die-response", &mut dr, steps * 100));
        for (zones, lanes) in [(10, 10), (49, 245), (300, 1500)] {
            figures.push(first_principles(zones, lanes, steps));
        }
    }
    args.say(format!(
        "{steps} timed 1 s steps per model after {WARM_UP} warm-up (die-response: 100 x); ms per \
         step, nearest rank; cpu: the thread's CPU time"
    ));
    args.say(format!(
        "{:<17} {:>5} {:>5} {:>9} {:>9} {:>9} {:>14}",
        "model", "zones", "lanes", "cpu p50", "wall p50", "wall p99", "process s/wall s"
    ));
    for f in &figures {
        args.say(format!(
            "{:<17} {:>5} {:>5} {:>9.3} {:>9.3} {:>9.3} {:>14.1}",
            f.model,
            f.zones,
            f.lanes,
            f.cpu_ms.p50,
            f.wall_ms.p50,
            f.wall_ms.p99,
            f.process_s_per_wall_s
        ));
    }
    let fp: Vec<&Figures> = figures
        .iter()
        .filter(|f| f.model == "first-principles" && f.zones >= 49)
        .collect();
    let x: Vec<f64> = fp.iter().map(|f| f.zones as f64).collect();
    let exponent = loglog_slope(&x, &fp.iter().map(|f| f.cpu_ms.p50).collect::<Vec<_>>());
    args.say(format!(
        "cost growth of the first-principles step, log-log least squares of cpu p50 against \
         zones: {exponent:.2}"
    ));
    if args.json {
        let sizes: Vec<serde_json::Value> = figures
            .iter()
            .map(|f| {
                serde_json::json!({
                    "model": f.model,
                    "zones": f.zones,
                    "lanes": f.lanes,
                    "samples": f.cpu_ms.samples,
                    "cpu_ms": { "p50": f.cpu_ms.p50, "p99": f.cpu_ms.p99, "max": f.cpu_ms.max },
                    "wall_ms": { "p50": f.wall_ms.p50, "p99": f.wall_ms.p99, "max": f.wall_ms.max },
                    "process_s_per_wall_s": f.process_s_per_wall_s,
                })
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "bench": "line_models",
                "unit": "ms per 1 s process step",
                "statistic": "nearest-rank p50/p99 over the timed steps of one run",
                "sizes": sizes,
                "exponent_cpu_p50_vs_zones": exponent,
            })
        );
    }
}
