//! Control step time (IMC: QP solve + bookkeeping; industrial) p50/p99 at 49 zones / 245 lanes
//! and 300 zones / 1500 lanes, in closed loop on the die response model. Also writes each size's
//! offline QP (`optimal_setpoints`) with clarabel's answer to JSON for the independent-solver
//! comparison `benches/control_qp_compare.py`.
//!
//! Run: `cargo bench -p filmcd-core --bench control_step`

use std::time::Instant;

use filmcd_bench::quantile;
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

/// Times `steps` closed-loop steps (after 10 warm-up steps); returns (p50, p99) in seconds.
fn time_steps(ctrl: &mut dyn CdController, m: &ControlModel, steps: usize) -> (f64, f64) {
    let roles = roles(m.zones);
    let mut applied = vec![50.0; m.zones];
    applied[m.zones / 3] = 47.0;
    let kp_gr: DMatrix<f64> = m.gr() * m.kp;
    let dist = disturbance(m.lanes);
    let valid = vec![true; m.lanes];
    let mut w = DVector::from_column_slice(&applied);
    let mut ring = vec![applied.clone(); m.delay];
    let mut out = vec![0.0; m.zones];
    let mut times = Vec::with_capacity(steps);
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
        let t0 = Instant::now();
        let _ = ctrl.step(&input, &mut out);
        let dt = t0.elapsed().as_secs_f64();
        if i >= 10 {
            times.push(dt);
        }
        applied.copy_from_slice(&out);
        ring.rotate_right(1);
        ring[0].copy_from_slice(&applied);
        for (wj, uj) in w.iter_mut().zip(&ring[m.delay - 1]) {
            *wj = m.alpha * *wj + (1.0 - m.alpha) * uj;
        }
    }
    times.sort_by(f64::total_cmp);
    (quantile(&times, 0.5), quantile(&times, 0.99))
}

fn main() {
    let out_dir = env!("CARGO_TARGET_TMPDIR");
    println!(
        "{:>6} {:>6} {:>12} {:>12} {:>12} {:>12} {:>12}",
        "zones", "lanes", "imc p50 ms", "imc p99 ms", "ind p50 ms", "ind p99 ms", "optimal ms"
    );
    for (zones, steps) in [(49, 300), (300, 60)] {
        let m = model(zones);
        let t = tuning();
        let mut imc = Imc::new(m.clone(), t).expect("imc");
        let (imc50, imc99) = time_steps(&mut imc, &m, steps);
        let it = IndustrialTuning {
            k: 0.5,
            beta: 0.7,
            gamma: 0.05,
            mu: 0.02,
        };
        let mut ind = Industrial::new(m.clone(), it).expect("industrial");
        let (ind50, ind99) = time_steps(&mut ind, &m, steps);

        let roles = roles(m.zones);
        let mut held = vec![50.0; m.zones];
        held[m.zones / 3] = 47.0;
        let dist: Vec<f64> = disturbance(m.lanes).iter().map(|v| 3.0 * v).collect();
        let valid = vec![true; m.lanes];
        let mut u = vec![0.0; m.zones];
        let t0 = Instant::now();
        optimal_setpoints(&m, &t, &roles, &held, &dist, &valid, &mut u).expect("optimal");
        let opt_s = t0.elapsed().as_secs_f64();
        println!(
            "{:>6} {:>6} {:>12.3} {:>12.3} {:>12.3} {:>12.3} {:>12.3}",
            m.zones,
            m.lanes,
            imc50 * 1e3,
            imc99 * 1e3,
            ind50 * 1e3,
            ind99 * 1e3,
            opt_s * 1e3
        );

        let mut weights = vec![false; m.lanes];
        controlled_lanes(&m, &roles, &mut weights);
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
            "imc_step_p50_s": imc50,
            "optimal_total_s": opt_s,
        });
        let path = format!("{out_dir}/control_qp_{}.json", m.zones);
        std::fs::write(&path, json.to_string()).expect("write json");
        println!("       QP for the comparison: {path}");
    }
}
