//! The model-based IMC controller of thesis §5.1.2 (Fig. 5.1).
//!
//! Per traverse t:
//! 1. internal model `ŷ(t) = kp Gr w(t)`, `w(t) = α w(t−1) + (1−α) u_applied(t−d)`
//!    (Eq. 5.1–5.2, driven by the setpoints actually applied, which is also the anti-windup);
//! 2. disturbance estimate `d̂ = y − ŷ` on the usable lanes;
//! 3. dynamic compensation per lane (Eq. 5.33–5.34):
//!    `Gc(z^-1) = (1 − α z^-1)/(1 − α) · (1 − β)/(1 − β z^-1)`, the inverse of the invertible
//!    part of the model (Eq. 5.30) times the low-pass filter Gf (Eq. 5.32);
//! 4. the non-linear element: `u = argmin ‖kp Gr u + Gc d̂‖₂` (Eq. 5.8) under the constraints
//!    (see [`super::qp`]), so the output itself satisfies them.
//!
//! After the step, the model's steady state for the new setpoints, `kp Gr u + d̂`, and its 2σ
//! ([`CdController::predicted_two_sigma_pct`], see `super::steady_state`).
//!
//! The mean equality needs the automatic zones' mean to reach the operating mean; with a move
//! limit Δ the mean target walks there by at most Δ/2 per traverse, so that a start or a zone
//! returning to automatic away from the operating mean stays feasible.

// Loops over zones and lanes index several parallel buffers; a range reads clearer than zips.
#![allow(clippy::needless_range_loop)]

use nalgebra::{DMatrix, DVector};

use super::config::{ConfigError, ControlModel, ImcTuning};
use super::lanes::step_weights;
use super::qp::{CdQp, HELD_BAND_PCT, QpBuildError, QpData};
use super::steady_state::SteadyState;
use super::{
    CdController, ControlInput, HoldReason, StepStatus, ZoneState, check_input, hold, sane_pct,
};

/// Error constructing an [`Imc`].
#[derive(Debug, thiserror::Error)]
pub enum ImcBuildError {
    /// Invalid model or tuning.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The QP could not be set up.
    #[error(transparent)]
    Qp(#[from] QpBuildError),
}

/// IMC controller with a constrained QP (Eq. 5.8) and dead-time compensator (Eq. 5.28–5.34).
pub struct Imc {
    model: ControlModel,
    tuning: ImcTuning,
    kp_gr: DMatrix<f64>,
    qp: CdQp,
    roles: Vec<ZoneState>,
    roles_set: bool,
    /// u_applied(t−1) … u_applied(t−d), ring of d rows of N; `ring_head` is t−1.
    u_hist: Vec<f64>,
    ring_head: usize,
    w: DVector<f64>,
    y_hat: DVector<f64>,
    gc_in_prev: Vec<f64>,
    gc_out_prev: Vec<f64>,
    gc_primed: Vec<bool>,
    weights: Vec<f64>,
    dhat_c: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    last: Vec<f64>,
    steady: SteadyState,
}

impl Imc {
    /// Builds the controller (and its QP, once) at rest at 50 %; call
    /// [`CdController::reset_to`] with the applied setpoints before the first step.
    pub fn new(model: ControlModel, tuning: ImcTuning) -> Result<Self, ImcBuildError> {
        model.validate()?;
        tuning.validate()?;
        let (n, m, d) = (model.zones, model.lanes, model.delay);
        let kp_gr = model.gr() * model.kp;
        let qp = CdQp::new(
            &model,
            tuning.bending_limit_pct,
            tuning.max_iter,
            tuning.time_limit_ms / 1e3,
        )?;
        let mut me = Self {
            model,
            tuning,
            kp_gr,
            qp,
            roles: vec![ZoneState::Auto; n],
            roles_set: false,
            u_hist: vec![50.0; n * d],
            ring_head: 0,
            w: DVector::from_element(n, 50.0),
            y_hat: DVector::zeros(m),
            gc_in_prev: vec![0.0; m],
            gc_out_prev: vec![0.0; m],
            gc_primed: vec![false; m],
            weights: vec![0.0; m],
            dhat_c: vec![0.0; m],
            lo: vec![0.0; n],
            hi: vec![100.0; n],
            last: vec![50.0; n],
            steady: SteadyState::new(n, m),
        };
        me.reset_to(&vec![50.0; n]);
        Ok(me)
    }

    /// The model this controller was built with.
    pub fn model(&self) -> &ControlModel {
        &self.model
    }

    /// Advances the internal model by one traverse with the setpoints applied since the last one.
    fn advance_model(&mut self, applied: &[f64]) {
        let (n, d) = (self.model.zones, self.model.delay);
        self.ring_head = (self.ring_head + d - 1) % d;
        self.u_hist[self.ring_head * n..(self.ring_head + 1) * n].copy_from_slice(applied);
        let oldest = (self.ring_head + d - 1) % d; // t − d
        let a = self.model.alpha;
        for (j, wj) in self.w.iter_mut().enumerate() {
            *wj = a * *wj + (1.0 - a) * self.u_hist[oldest * n + j];
        }
        self.y_hat.gemv(1.0, &self.kp_gr, &self.w, 0.0);
    }

    /// Gc of Eq. 5.33 on each usable lane's d̂; unusable lanes keep their filter state.
    fn compensate(&mut self, profile: &[f64]) {
        let (a, b) = (self.model.alpha, self.tuning.filter_beta);
        let gain = (1.0 - b) / (1.0 - a);
        for lane in 0..self.model.lanes {
            if self.weights[lane] == 0.0 {
                self.dhat_c[lane] = self.gc_out_prev[lane];
                continue;
            }
            let dhat = profile[lane] - self.y_hat[lane];
            if !self.gc_primed[lane] {
                // At rest: past input and output equal the present input (bumpless).
                self.gc_in_prev[lane] = dhat;
                self.gc_out_prev[lane] = dhat;
                self.gc_primed[lane] = true;
            }
            let out = b * self.gc_out_prev[lane] + gain * (dhat - a * self.gc_in_prev[lane]);
            self.gc_in_prev[lane] = dhat;
            self.gc_out_prev[lane] = out;
            self.dhat_c[lane] = out;
        }
    }

    /// Mean target of this traverse (see the module docs).
    fn mean_target(&self, applied: &[f64]) -> f64 {
        let (sum, count) = self
            .roles
            .iter()
            .zip(applied)
            .filter(|(r, _)| !r.is_held())
            .fold((0.0, 0usize), |(s, c), (_, u)| (s + u, c + 1));
        let current = sum / count.max(1) as f64;
        let goal = self.tuning.operating_mean_pct;
        match self.tuning.max_move_pct {
            Some(step) => current + (goal - current).clamp(-0.5 * step, 0.5 * step),
            None => goal,
        }
    }

    fn try_step(&mut self, input: &ControlInput, out: &mut [f64]) -> Result<(), HoldReason> {
        let (n, m) = (self.model.zones, self.model.lanes);
        check_input(input, out.len(), n, m)?;
        self.advance_model(input.applied_pct);
        if !self.roles_set || self.roles.as_slice() != input.roles {
            self.roles.copy_from_slice(input.roles);
            self.qp.set_roles(&self.roles).map_err(HoldReason::Solver)?;
            self.roles_set = true;
        }
        step_weights(
            &self.model,
            &self.roles,
            input.lane_profile_pct,
            input.lane_valid,
            &mut self.weights,
        )?;
        self.compensate(input.lane_profile_pct);
        let max_move = self.tuning.max_move_pct.unwrap_or(100.0);
        for j in 0..n {
            let u = input.applied_pct[j];
            (self.lo[j], self.hi[j]) = if self.roles[j].is_held() {
                (u - HELD_BAND_PCT, u + HELD_BAND_PCT)
            } else {
                ((u - max_move).max(0.0), (u + max_move).min(100.0))
            };
        }
        let data = QpData {
            weights: &self.weights,
            dhat: &self.dhat_c,
            lo: &self.lo,
            hi: &self.hi,
            u_ref: input.applied_pct,
            mean: self.mean_target(input.applied_pct),
        };
        let u = self.qp.solve(&data).map_err(HoldReason::Solver)?;
        for j in 0..n {
            // Held zones get their exact value; solver round-off is clipped into the box.
            out[j] = if self.roles[j].is_held() {
                input.applied_pct[j]
            } else {
                u[j].clamp(self.lo[j], self.hi[j])
            };
        }
        // d̂ = y − ŷ with ŷ = kp Gr w of this traverse (`advance_model`).
        self.steady.predict(
            &self.kp_gr,
            out,
            |j| self.w[j],
            input.lane_profile_pct,
            input.lane_valid,
        );
        Ok(())
    }
}

impl CdController for Imc {
    fn step(&mut self, input: &ControlInput, out_pct: &mut [f64]) -> StepStatus {
        match self.try_step(input, out_pct) {
            Ok(()) => {
                self.last.copy_from_slice(out_pct);
                StepStatus::Updated
            }
            Err(reason) => {
                self.steady.clear();
                hold(input, &self.last, out_pct, reason)
            }
        }
    }

    fn predicted_two_sigma_pct(&self) -> Option<f64> {
        self.steady.two_sigma_pct()
    }

    fn reset_to(&mut self, applied_pct: &[f64]) {
        let n = self.model.zones;
        for j in 0..n {
            let u = sane_pct(applied_pct.get(j).copied().unwrap_or(50.0));
            self.w[j] = u;
            self.last[j] = u;
            for row in 0..self.model.delay {
                self.u_hist[row * n + j] = u;
            }
        }
        self.gc_primed.fill(false);
        self.steady.clear();
        self.y_hat.gemv(1.0, &self.kp_gr, &self.w, 0.0);
    }
}
