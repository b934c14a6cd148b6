//! The observer-based IMC (thesis §5.2): offline gain design time (mode by mode on the
//! realisation of the Eq. 5.1 model, every spatial mode kept) and the controller's step time
//! (observer update, steady-state disturbance of Eq. 5.38, G_c and the dense QP of Eq. 5.39) in
//! closed loop on the die response model, at 49 zones / 245 lanes and 300 / 1500.
//!
//! Run: `cargo bench -p filmcd-core --bench observer -- [--json] [--samples N] [--reps R]`
//!
//! Statistic, fixed before measuring: design time is one design per size (the GA is seeded, so
//! a repetition repeats the same work), reported with its J₁ against the Kalman gain's. Step
//! time: R repetitions (default 3) of N timed steps (default 200) after 10 warm-up steps; per
//! repetition the nearest-rank p50 and p99 of the wall time, the figure the median over the
//! repetitions (`filmcd_bench::Repeated`), the thread's CPU time beside it.

use std::time::Instant;

use filmcd_bench::{BenchArgs, Repeated, thread_cpu_s};
use filmcd_core::control::observer::{DesignSettings, design_modal, kalman_modal};
use filmcd_core::control::{
    CdController, ControlInput, ControlModel, ImcTuning, Observer, ZoneState,
};
use filmcd_core::model::modal::{ModalModel, ModeSelection};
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

/// Times `steps` closed-loop steps after 10 warm-up steps: each step's wall and CPU time, ms.
fn time_steps(ctrl: &mut dyn CdController, m: &ControlModel, steps: usize) -> (Vec<f64>, Vec<f64>) {
    let roles = roles(m.zones);
    let mut applied = vec![50.0; m.zones];
    applied[m.zones / 3] = 47.0;
    let kp_gr: DMatrix<f64> = m.gr() * m.kp;
    let dist = disturbance(m.lanes);
    let valid = vec![true; m.lanes];
    let mut w = DVector::from_column_slice(&applied);
    let mut ring = vec![applied.clone(); m.delay];
    let mut out = vec![0.0; m.zones];
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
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
        let (t0, c0) = (Instant::now(), thread_cpu_s());
        let _ = ctrl.step(&input, &mut out);
        if i >= 10 {
            wall.push(t0.elapsed().as_secs_f64() * 1e3);
            cpu.push((thread_cpu_s() - c0) * 1e3);
        }
        applied.copy_from_slice(&out);
        ring.rotate_right(1);
        ring[0].copy_from_slice(&applied);
        for (wj, uj) in w.iter_mut().zip(&ring[m.delay - 1]) {
            *wj = m.alpha * *wj + (1.0 - m.alpha) * uj;
        }
    }
    (wall, cpu)
}

fn main() {
    let args = BenchArgs::from_env("observer [--json] [--samples N] [--reps R]", false);
    let (steps, reps) = (args.samples.unwrap_or(200), args.reps.unwrap_or(3));
    args.say(
        "| zones / lanes | design s | J₁ designed / Kalman | step p50 ms | step p99 ms | CPU p50 / p99 ms |",
    );
    args.say("|---|---|---|---|---|---|");
    let mut sizes = Vec::new();
    for zones in [49, 300] {
        let m = model(zones);
        let om = ModalModel::realise(&m, ModeSelection::Count(zones))
            .expect("realise")
            .observer_model();
        let t0 = Instant::now();
        let design = design_modal(&om, &DesignSettings::default()).expect("design");
        let design_s = t0.elapsed().as_secs_f64();
        let kalman = kalman_modal(&om).expect("kalman");
        let gains: Vec<DMatrix<f64>> = design.modes.iter().map(|d| d.gain.clone()).collect();
        let (wall, cpu): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (0..reps)
            .map(|_| {
                let mut obs = Observer::new(om.clone(), gains.clone(), m.clone(), tuning())
                    .expect("observer");
                time_steps(&mut obs, &m, steps)
            })
            .unzip();
        let (wall, cpu) = (Repeated::of(&wall), Repeated::of(&cpu));
        args.say(format!(
            "| {zones} / {} | {design_s:.1} | {:.4} / {:.4} | {:.2} | {:.2} | {:.2} / {:.2} |",
            m.lanes,
            design.j1(),
            kalman.j1(),
            wall.p50,
            wall.p99,
            cpu.p50,
            cpu.p99
        ));
        sizes.push(serde_json::json!({
            "zones": zones,
            "lanes": m.lanes,
            "design_s": design_s,
            "j1_designed": design.j1(),
            "j1_kalman": kalman.j1(),
            "step_ms": {
                "p50": wall.p50, "p99": wall.p99,
                "pooled": { "p50": wall.pooled.p50, "p99": wall.pooled.p99, "max": wall.pooled.max },
            },
            "cpu_ms": { "p50": cpu.p50, "p99": cpu.p99 },
            "samples_per_rep": steps,
            "reps": reps,
        }));
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "bench": "observer",
                "statistic": "median over repetitions of nearest-rank p50/p99; pooled beside",
                "sizes": sizes,
            })
        );
    }
}
