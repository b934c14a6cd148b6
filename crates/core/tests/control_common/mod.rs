//! Shared closed-loop harness for the controller tests: the die response model of thesis
//! Eq. 4.1/5.1 as the plant, `y(t) = kp Gr w(t) + d`, `w(t) = α w(t−1) + (1−α) u(t−d)`.
#![allow(dead_code)]

use filmcd_core::control::{
    CdController, ControlInput, ControlModel, ImcTuning, IndustrialTuning, StepStatus, ZoneState,
    controlled_lanes, optimal_setpoints, two_sigma,
};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const ALPHA: f64 = 0.5;
pub const DELAY: usize = 2;

pub fn plant_model() -> ControlModel {
    ControlModel::thesis_49(ALPHA, DELAY)
}

/// The controllers' model: gain and width off the plant's by the given factors.
pub fn mismatched(gain: f64, width: f64) -> ControlModel {
    let p = plant_model();
    ControlModel {
        kp: p.kp * gain,
        sigma2: p.sigma2 * width,
        ..p
    }
}

pub fn imc_tuning() -> ImcTuning {
    ImcTuning {
        operating_mean_pct: 50.0,
        max_move_pct: Some(5.0),
        bending_limit_pct: None,
        filter_beta: 0.5,
        max_iter: 100,
        // A wall-time limit makes a step's outcome depend on the machine's load (a loaded 2-core
        // box has held a step at 1 s); the tests judge outcomes, so the limit stays out of reach.
        time_limit_ms: 60_000.0,
    }
}

pub fn industrial_tuning() -> IndustrialTuning {
    IndustrialTuning {
        k: 0.5,
        beta: 0.7,
        gamma: 0.05,
        mu: 0.02,
    }
}

/// Edge zones at both ends, automatic in between.
pub fn roles(n: usize) -> Vec<ZoneState> {
    let mut r = vec![ZoneState::Auto; n];
    r[0] = ZoneState::Edge;
    r[n - 1] = ZoneState::Edge;
    r
}

/// Seeded smooth random profile (Gaussian-smoothed white noise, 2σ ≈ `two_sigma_pct`) plus
/// thicker edges, mean-free as a % deviation from the mean (Eq. 4.3).
pub fn disturbance(lanes: usize, seed: u64, two_sigma_pct: f64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let white: Vec<f64> = (0..lanes).map(|_| rng.random_range(-1.0..1.0)).collect();
    let width = 8.0f64;
    let mut d: Vec<f64> = (0..lanes)
        .map(|i| {
            let (mut s, mut wsum) = (0.0, 0.0);
            for (j, v) in white.iter().enumerate() {
                let x = (i as f64 - j as f64) / width;
                let w = (-0.5 * x * x).exp();
                s += w * v;
                wsum += w;
            }
            s / wsum
        })
        .collect();
    let scale = two_sigma_pct / two_sigma(&d, &vec![true; lanes]).unwrap();
    for v in &mut d {
        *v *= scale;
    }
    for (i, v) in d.iter_mut().enumerate() {
        let from_edge = i.min(lanes - 1 - i) as f64;
        *v += 4.0 * (-from_edge / 4.0).exp();
    }
    let mean = d.iter().sum::<f64>() / lanes as f64;
    d.iter_mut().for_each(|v| *v -= mean);
    d
}

pub struct Plant {
    pub model: ControlModel,
    kp_gr: DMatrix<f64>,
    w: DVector<f64>,
    ring: Vec<Vec<f64>>,
    pub dist: Vec<f64>,
}

impl Plant {
    pub fn at_rest(model: ControlModel, u0: &[f64], dist: Vec<f64>) -> Self {
        Self {
            kp_gr: model.gr() * model.kp,
            w: DVector::from_column_slice(u0),
            ring: vec![u0.to_vec(); model.delay],
            dist,
            model,
        }
    }

    /// Noise-free profile now.
    pub fn profile(&self) -> Vec<f64> {
        let y = &self.kp_gr * &self.w;
        y.iter().zip(&self.dist).map(|(a, b)| a + b).collect()
    }

    /// Profile of a steady state at `u`.
    pub fn steady_profile(&self, u: &[f64]) -> Vec<f64> {
        let y = &self.kp_gr * DVector::from_column_slice(u);
        y.iter().zip(&self.dist).map(|(a, b)| a + b).collect()
    }

    /// Applies the new setpoints u(t) and advances to t + 1.
    pub fn apply(&mut self, u: &[f64]) {
        self.ring.rotate_right(1);
        self.ring[0].copy_from_slice(u);
        let oldest = &self.ring[self.model.delay - 1];
        let a = self.model.alpha;
        for (w, u) in self.w.iter_mut().zip(oldest) {
            *w = a * *w + (1.0 - a) * u;
        }
    }
}

/// Result of a closed-loop run.
pub struct Run {
    /// Setpoints after every step.
    pub u: Vec<Vec<f64>>,
    /// Noise-free profile seen at every step.
    pub y: Vec<Vec<f64>>,
    pub statuses: Vec<StepStatus>,
}

/// Runs `steps` traverses from rest at `u0`; `noise` is the 1σ white gauge noise in %.
pub fn run(
    ctrl: &mut dyn CdController,
    plant: &mut Plant,
    roles: &[ZoneState],
    u0: &[f64],
    steps: usize,
    noise: f64,
    seed: u64,
) -> Run {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let lanes = plant.model.lanes;
    let valid = vec![true; lanes];
    let mut applied = u0.to_vec();
    let mut out = vec![0.0; u0.len()];
    let mut res = Run {
        u: vec![],
        y: vec![],
        statuses: vec![],
    };
    for _ in 0..steps {
        let clean = plant.profile();
        let measured: Vec<f64> = clean
            .iter()
            .map(|v| v + noise * rng.random_range(-1.7..1.7))
            .collect();
        let input = ControlInput {
            lane_profile_pct: &measured,
            lane_valid: &valid,
            applied_pct: &applied,
            roles,
        };
        let st = ctrl.step(&input, &mut out);
        applied.copy_from_slice(&out);
        plant.apply(&applied);
        res.u.push(applied.clone());
        res.y.push(clean);
        res.statuses.push(st);
    }
    res
}

pub fn controlled_mask(model: &ControlModel, roles: &[ZoneState]) -> Vec<bool> {
    let mut m = vec![false; model.lanes];
    controlled_lanes(model, roles, &mut m);
    m
}

/// Mean 2σ over the last `tail` profiles of a run, controlled lanes only.
pub fn tail_two_sigma(run: &Run, mask: &[bool], tail: usize) -> f64 {
    let ys = &run.y[run.y.len() - tail..];
    ys.iter().map(|y| two_sigma(y, mask).unwrap()).sum::<f64>() / tail as f64
}

/// 2σ of the best reachable steady state for the plant's disturbance.
pub fn optimal_two_sigma(plant: &Plant, roles: &[ZoneState], held: &[f64]) -> (f64, Vec<f64>) {
    let mut u = vec![0.0; plant.model.zones];
    let valid = vec![true; plant.model.lanes];
    optimal_setpoints(
        &plant.model,
        &imc_tuning(),
        roles,
        held,
        &plant.dist,
        &valid,
        &mut u,
    )
    .unwrap();
    let y = plant.steady_profile(&u);
    (
        two_sigma(&y, &controlled_mask(&plant.model, roles)).unwrap(),
        u,
    )
}
