//! Control step time (IMC: QP solve + bookkeeping; industrial) in closed loop on the die
//! response model, with edge and manual zones and a bending limit, at 49 zones / 245 lanes and
//! 300 / 1500 (`--sweep`: 49, 100, 200, 300 zones, lanes 5 × zones, and the fitted exponent of
//! the p50 against zones). Also writes each size's offline QP (`optimal_setpoints`) with
//! clarabel's answer to JSON for the independent-solver comparison `control_qp_compare.py`.
//!
//! Run: `cargo bench -p filmcd-core --bench control_step -- [--json] [--sweep] [--samples N]
//! [--reps R] [--pace-ms T]`; with the comparison: `bash crates/core/benches/control_compare.sh
//! [flags]`.
//!
//! Statistic, fixed before measuring: R repetitions (default 5), each a fresh controller run
//! for N timed steps (default 1000) after 10 warm-up steps; per repetition the nearest-rank p50
//! and p99 of the wall time; the figure is the median over the repetitions, the pooled
//! percentiles over all R·N steps are printed beside it (`filmcd_bench::Repeated`), and the
//! thread's CPU time per step likewise (on a shared machine the wall-clock p99 of back-to-back
//! steps includes the time slices other processes took; the CPU time does not). `--pace-ms T`
//! idles T ms between steps (outside the timed part), as the controller does between traverses.

use std::time::{Duration, Instant};

use filmcd_bench::{BenchArgs, Repeated, SWEEP_ZONES, loglog_slope, thread_cpu_s};
use filmcd_core::control::{
    CdController, ControlInput, ControlModel, Imc, ImcTuning, Industrial, IndustrialTuning,
    ZoneState, controlled_lanes, optimal_setpoints,
};
use nalgebra::{DMatrix, DVector};

fn model(zones: usize) -> ControlModel {
    ControlModel {
        zones,
        lanes: 5 * zones,
        ..ControlModel::thesis_49(0.5, 2)
    }
}

fn tuning() -> ImcTuning {
    ImcTuning {
        operating_mean_pct: 50.0,
        max_move_pct: Some(5.0),
        bending_limit_pct: Some(12.0),
        filter_beta: 0.5,
        max_iter: 100,
        time_limit_ms: 1000.0,
    }
}

/// Deterministic smooth disturbance with thick edges (no RNG dependency in the bench).
fn disturbance(lanes: usize) -> Vec<f64> {
    let mut d: Vec<f64> = (0..lanes)
        .map(|i| {
            let x = i as f64;
            let from_edge = i.min(lanes - 1 - i) as f64;
            1.5 * (x / 23.0).sin() + 0.9 * (x / 7.3 + 1.0).sin() + 4.0 * (-from_edge / 4.0).exp()
        })
        .collect();
    let mean = d.iter().sum::<f64>() / lanes as f64;
    d.iter_mut().for_each(|v| *v -= mean);
    d
}

fn roles(n: usize) -> Vec<ZoneState> {
    let mut r = vec![ZoneState::Auto; n];
    r[0] = ZoneState::Edge;
    r[n - 1] = ZoneState::Edge;
    r[n / 3] = ZoneState::Manual;
    r
}

/// Times `steps` closed-loop steps (after 10 warm-up steps), `pace` apart; returns each step's
/// wall and CPU time in ms.
fn time_steps(
    ctrl: &mut dyn CdController,
    m: &ControlModel,
    steps: usize,
    pace: Duration,
) -> (Vec<f64>, Vec<f64>) {
    let roles = roles(m.zones);
    let mut applied = vec![50.0; m.zones];
    applied[m.zones / 3] = 47.0;
    let kp_gr: DMatrix<f64> = m.gr() * m.kp;
    let dist = disturbance(m.lanes);
    let valid = vec![true; m.lanes];
    let mut w = DVector::from_column_slice(&applied);
    let mut ring = vec![applied.clone(); m.delay];
    let mut out = vec![0.0; m.zones];
    let (mut times, mut cpu) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    ctrl.reset_to(&applied);
    for i in 0..steps + 10 {
        let y: Vec<f64> = (&kp_gr * &w)
            .iter()
            .zip(&dist)
            .map(|(a, b)| a + b)
            .collect();
        let input = ControlInput {
            lane_profile_pct: &y,
            lane_valid: &valid,
            applied_pct: &applied,
            roles: &roles,
        };
        if !pace.is_zero() {
            std::thread::sleep(pace);
        }
        let (t0, c0) = (Instant::now(), thread_cpu_s());
        let _ = ctrl.step(&input, &mut out);
        let dt = t0.elapsed().as_secs_f64() * 1e3;
        let dc = (thread_cpu_s() - c0) * 1e3;
        if i >= 10 {
            times.push(dt);
            cpu.push(dc);
        }
        applied.copy_from_slice(&out);
        ring.rotate_right(1);
        ring[0].copy_from_slice(&applied);
        for (wj, uj) in w.iter_mut().zip(&ring[m.delay - 1]) {
            *wj = m.alpha * *wj + (1.0 - m.alpha) * uj;
        }
    }
    (times, cpu)
}

const USAGE: &str = "control_step [--json] [--sweep] [--samples N] [--reps R] [--pace-ms T]";

fn industrial_tuning() -> IndustrialTuning {
    IndustrialTuning {
        k: 0.5,
        beta: 0.7,
        gamma: 0.05,
        mu: 0.02,
    }
}

/// `reps` fresh runs of a controller built by `make`, summarised: (wall, CPU).
fn timed_runs(
    make: &dyn Fn() -> Box<dyn CdController>,
    m: &ControlModel,
    reps: usize,
    steps: usize,
    pace: Duration,
) -> (Repeated, Repeated) {
    let (wall, cpu): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (0..reps)
        .map(|_| time_steps(make().as_mut(), m, steps, pace))
        .unzip();
    (Repeated::of(&wall), Repeated::of(&cpu))
}

/// The JSON of one controller's wall and CPU timings, in ms.
fn figures((r, cpu): &(Repeated, Repeated)) -> serde_json::Value {
    serde_json::json!({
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
    })
}

/// Solves the offline QP of one size and writes it with clarabel's answer for the comparison
/// script; returns the build + solve time in ms.
fn offline_qp(args: &BenchArgs, m: &ControlModel, t: &ImcTuning, imc_p50_ms: f64) -> f64 {
    let roles = roles(m.zones);
    let mut held = vec![50.0; m.zones];
    held[m.zones / 3] = 47.0;
    let dist: Vec<f64> = disturbance(m.lanes).iter().map(|v| 3.0 * v).collect();
    let valid = vec![true; m.lanes];
    let mut u = vec![0.0; m.zones];
    let t0 = Instant::now();
    optimal_setpoints(m, t, &roles, &held, &dist, &valid, &mut u).expect("optimal");
    let opt_ms = t0.elapsed().as_secs_f64() * 1e3;

    let mut weights = vec![false; m.lanes];
    controlled_lanes(m, &roles, &mut weights);
    let flags = |v: &mut dyn Iterator<Item = bool>| -> Vec<f64> {
        v.map(|b| if b { 1.0 } else { 0.0 }).collect()
    };
    let json = serde_json::json!({
        "zones": m.zones,
        "lanes": m.lanes,
        "kp": m.kp,
        "sigma2": m.sigma2,
        "lanes_per_zone": m.lanes_per_zone,
        "centre_offset": m.centre_offset,
        "operating_mean_pct": t.operating_mean_pct,
        "bending_limit_pct": t.bending_limit_pct.unwrap_or(1e4),
        "rho": 1e-6,
        "auto": flags(&mut roles.iter().map(|r| *r == ZoneState::Auto)),
        "held_pct": held,
        "weights": flags(&mut weights.iter().copied()),
        "disturbance_pct": dist,
        "clarabel_u": u,
        "imc_step_p50_s": imc_p50_ms / 1e3,
        "optimal_total_s": opt_ms / 1e3,
    });
    let path = format!(
        "{}/control_qp_{}.json",
        env!("CARGO_TARGET_TMPDIR"),
        m.zones
    );
    std::fs::write(&path, json.to_string()).expect("write json");
    args.say(format!("       QP for the comparison: {path}"));
    opt_ms
}

fn main() {
    let args = BenchArgs::from_env(USAGE, true);
    let (reps, steps) = (args.reps.unwrap_or(5), args.samples.unwrap_or(1000));
    let pace_ms = args.pace_ms.unwrap_or(0.0);
    let pace = Duration::from_secs_f64(pace_ms / 1e3);
    let sizes: &[usize] = if args.sweep { &SWEEP_ZONES } else { &[49, 300] };
    args.say(format!(
        "{reps} repetitions x {steps} steps, {pace_ms} ms apart; p50/p99: median over \
         repetitions of each one's nearest-rank percentile; pooled: all steps together; cpu: the \
         thread's CPU time per step; ms"
    ));
    args.say(format!(
        "{:>6} {:>6} {:>9} {:>9} {:>10} {:>10} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>11}",
        "zones",
        "lanes",
        "imc p50",
        "imc p99",
        "imc pool50",
        "imc pool99",
        "imc max",
        "cpu p50",
        "cpu p99",
        "ind p50",
        "ind p99",
        "ind max",
        "optimal ms"
    ));
    let mut rows = Vec::new();
    let (mut imc_p50s, mut ind_p50s) = (Vec::new(), Vec::new());
    for &zones in sizes {
        let m = model(zones);
        let t = tuning();
        let imc = timed_runs(
            &|| Box::new(Imc::new(m.clone(), t).expect("imc")),
            &m,
            reps,
            steps,
            pace,
        );
        let ind = timed_runs(
            &|| Box::new(Industrial::new(m.clone(), industrial_tuning()).expect("industrial")),
            &m,
            reps,
            steps,
            pace,
        );
        let opt_ms = offline_qp(&args, &m, &t, imc.0.p50);
        args.say(format!(
            "{:>6} {:>6} {:>9.3} {:>9.3} {:>10.3} {:>10.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>11.3}",
            m.zones,
            m.lanes,
            imc.0.p50,
            imc.0.p99,
            imc.0.pooled.p50,
            imc.0.pooled.p99,
            imc.0.pooled.max,
            imc.1.p50,
            imc.1.p99,
            ind.0.p50,
            ind.0.p99,
            ind.0.pooled.max,
            opt_ms
        ));
        imc_p50s.push(imc.0.p50);
        ind_p50s.push(ind.0.p50);
        rows.push(serde_json::json!({
            "zones": m.zones,
            "lanes": m.lanes,
            "imc": figures(&imc),
            "industrial": figures(&ind),
            "optimal_build_solve": opt_ms,
        }));
    }
    let mut report = serde_json::json!({
        "bench": "control_step",
        "unit": "ms",
        "reps": reps,
        "samples_per_rep": steps,
        "pace_ms": pace_ms,
        "statistic": "median over repetitions of nearest-rank p50/p99; pooled over all samples beside",
        "sizes": rows,
    });
    if args.sweep {
        let x: Vec<f64> = sizes.iter().map(|&z| z as f64).collect();
        let (e_imc, e_ind) = (loglog_slope(&x, &imc_p50s), loglog_slope(&x, &ind_p50s));
        args.say(format!(
            "cost growth, log-log least squares of p50 against zones: IMC {e_imc:.2}, industrial {e_ind:.2}"
        ));
        report["exponent_p50_vs_zones"] = serde_json::json!({ "imc": e_imc, "industrial": e_ind });
    }
    if args.json {
        println!("{report}");
    }
}
