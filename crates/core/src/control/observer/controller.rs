//! The observer-based controller's step (see the module docs of `control::observer`).

// Loops over zones, lanes and modes index several parallel buffers.
#![allow(clippy::needless_range_loop)]

use nalgebra::{DMatrix, DVector};

use super::ObserverModel;
use crate::control::config::{ConfigError, ControlModel, ImcTuning};
use crate::control::dense_qp::{DenseQp, DenseQpData};
use crate::control::lanes::step_weights;
use crate::control::qp::{HELD_BAND_PCT, QpBuildError};
use crate::control::{
    CdController, ControlInput, HoldReason, StepStatus, ZoneState, check_input, hold, sane_pct,
};

/// Error constructing an [`Observer`].
#[derive(Debug, thiserror::Error)]
pub enum ObserverBuildError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Qp(#[from] QpBuildError),
    #[error("observer: {0}")]
    Shape(String),
    #[error("observer: mode {mode}: I − A is singular (a pole at 1): no steady state")]
    NoSteadyState { mode: usize },
}

/// The observer-based IMC of thesis §5.2.
pub struct Observer {
    model: ObserverModel,
    /// K_k (n_k × 1) per mode.
    gains: Vec<DMatrix<f64>>,
    owner: ControlModel,
    tuning: ImcTuning,
    /// α of G_c (Eq. 5.33): the slowest pole of the modes.
    alpha: f64,
    /// Steady-state gain of each mode's observer gain, h_k = C_k (I − A_k)⁻¹ K_k (that of its
    /// input, g_k = C_k (I − A_k)⁻¹ B_k + D_k, is in the QP's G_ss = U diag(g) Vᵀ).
    h_ss: Vec<f64>,
    /// Per mode, the steady state per unit input and per unit residual: (I − A_k)⁻¹ B_k and
    /// (I − A_k)⁻¹ K_k (a bumpless reset sets the state from them without allocating).
    rest_input: Vec<DVector<f64>>,
    rest_gain: Vec<DVector<f64>>,
    /// y₀ − G_ss u₀ (M).
    ss_offset: DVector<f64>,
    qp: DenseQp,
    states: Vec<DVector<f64>>,
    /// Scratch per mode for the state update, and C_k x̃_k + D_k ũ_k.
    scratch: Vec<DVector<f64>>,
    mode_outputs: Vec<f64>,
    /// ũ_k and u_kᵀ r of the last step.
    u_modes: Vec<f64>,
    r_modes: Vec<f64>,
    roles: Vec<ZoneState>,
    roles_set: bool,
    residual: Vec<f64>,
    disturbance: Vec<f64>,
    offset: Vec<f64>,
    gc_in_prev: Vec<f64>,
    gc_out_prev: Vec<f64>,
    gc_primed: Vec<bool>,
    weights: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    last: Vec<f64>,
}

impl Observer {
    /// Builds the controller at rest at 50 %. `gains` has one n_k × 1 gain per mode; `owner`
    /// assigns lanes to zones (edge lanes, the fit weights) as for the other controllers.
    pub fn new(
        model: ObserverModel,
        gains: Vec<DMatrix<f64>>,
        owner: ControlModel,
        tuning: ImcTuning,
    ) -> Result<Self, ObserverBuildError> {
        owner.validate()?;
        tuning.validate()?;
        let (n, m, r) = (model.zones(), model.lanes(), model.modes.len());
        if (owner.zones, owner.lanes) != (n, m)
            || model.input_modes.ncols() != r
            || model.output_modes.ncols() != r
            || gains.len() != r
        {
            return Err(ObserverBuildError::Shape(format!(
                "model {m} lanes × {n} zones with {r} modes, {} gains, controller model {} × {}",
                gains.len(),
                owner.lanes,
                owner.zones
            )));
        }
        let (mut g_ss, mut h_ss, mut alpha) = (Vec::new(), Vec::new(), 0.0f64);
        let (mut rest_input, mut rest_gain) = (Vec::new(), Vec::new());
        for (k, (mode, gain)) in model.modes.iter().zip(&gains).enumerate() {
            let nk = mode.a.nrows();
            if gain.shape() != (nk, 1) || mode.b.shape() != (nk, 1) || mode.c.shape() != (1, nk) {
                return Err(ObserverBuildError::Shape(format!("mode {k}: shapes")));
            }
            let inv = (DMatrix::identity(nk, nk) - &mode.a)
                .try_inverse()
                .ok_or(ObserverBuildError::NoSteadyState { mode: k })?;
            g_ss.push((&mode.c * &inv * &mode.b)[(0, 0)] + mode.d);
            h_ss.push((&mode.c * &inv * gain)[(0, 0)]);
            rest_input.push((&inv * &mode.b).column(0).into_owned());
            rest_gain.push((&inv * gain).column(0).into_owned());
            let radius = mode
                .a
                .complex_eigenvalues()
                .iter()
                .fold(0.0f64, |r, e| r.max(e.norm()));
            alpha = alpha.max(radius);
        }
        let u = &model.output_modes;
        let v = &model.input_modes;
        let g_full = u * DMatrix::from_diagonal(&DVector::from_vec(g_ss)) * v.transpose();
        let ss_offset = &model.output_offset - &g_full * &model.input_offset;
        let qp = DenseQp::new(
            g_full,
            tuning.bending_limit_pct,
            tuning.max_iter,
            tuning.time_limit_ms / 1e3,
        )?;
        let states: Vec<DVector<f64>> = model
            .modes
            .iter()
            .map(|md| DVector::zeros(md.a.nrows()))
            .collect();
        let mut me = Self {
            scratch: states.clone(),
            mode_outputs: vec![0.0; r],
            gains,
            owner,
            tuning,
            alpha: alpha.min(0.999),
            h_ss,
            rest_input,
            rest_gain,
            ss_offset,
            qp,
            states,
            u_modes: vec![0.0; r],
            r_modes: vec![0.0; r],
            roles: vec![ZoneState::Auto; n],
            roles_set: false,
            residual: vec![0.0; m],
            disturbance: vec![0.0; m],
            offset: vec![0.0; m],
            gc_in_prev: vec![0.0; m],
            gc_out_prev: vec![0.0; m],
            gc_primed: vec![false; m],
            weights: vec![0.0; m],
            lo: vec![0.0; n],
            hi: vec![100.0; n],
            last: vec![50.0; n],
            model,
        };
        me.reset_to(&vec![50.0; n]);
        Ok(me)
    }

    /// ũ_k = v_kᵀ (u − u₀) into `u_modes`.
    fn project_inputs(&mut self, applied: &[f64]) {
        project(&self.model, applied, &mut self.u_modes);
    }

    /// Eq. 5.9, one traverse on, with the setpoints applied since the last step and the last
    /// step's residual.
    fn advance(&mut self, applied: &[f64]) {
        self.project_inputs(applied);
        for (k, mode) in self.model.modes.iter().enumerate() {
            let next = &mut self.scratch[k];
            next.gemv(1.0, &mode.a, &self.states[k], 0.0);
            next.axpy(self.u_modes[k], &mode.b.column(0), 1.0);
            next.axpy(self.r_modes[k], &self.gains[k].column(0), 1.0);
            std::mem::swap(&mut self.states[k], next);
        }
    }

    /// r = y − C x̃ − D ũ on the usable lanes (0 elsewhere), and its mode coordinates.
    fn residual(&mut self, profile: &[f64]) {
        let u = &self.model.output_modes;
        for (k, md) in self.model.modes.iter().enumerate() {
            let cx: f64 =
                md.c.iter()
                    .zip(self.states[k].iter())
                    .map(|(a, b)| a * b)
                    .sum();
            self.mode_outputs[k] = cx + md.d * self.u_modes[k];
        }
        let outputs = &self.mode_outputs;
        for l in 0..self.residual.len() {
            self.residual[l] = if self.weights[l] > 0.0 {
                let y_hat = self.model.output_offset[l]
                    + (0..outputs.len())
                        .map(|k| u[(l, k)] * outputs[k])
                        .sum::<f64>();
                profile[l] - y_hat
            } else {
                0.0
            };
        }
        for k in 0..self.r_modes.len() {
            self.r_modes[k] = (0..u.nrows()).map(|l| u[(l, k)] * self.residual[l]).sum();
        }
    }

    /// (I + C(I − A)⁻¹K) r = r + U diag(h) Uᵀ r, then G_c per usable lane (as the IMC's).
    fn compensate(&mut self) {
        let u = &self.model.output_modes;
        let (a, b) = (self.alpha, self.tuning.filter_beta);
        let gain = (1.0 - b) / (1.0 - a);
        for l in 0..self.disturbance.len() {
            if self.weights[l] == 0.0 {
                self.disturbance[l] = self.gc_out_prev[l];
                continue;
            }
            let d = self.residual[l]
                + (0..self.h_ss.len())
                    .map(|k| u[(l, k)] * self.h_ss[k] * self.r_modes[k])
                    .sum::<f64>();
            if !self.gc_primed[l] {
                self.gc_in_prev[l] = d;
                self.gc_out_prev[l] = d;
                self.gc_primed[l] = true;
            }
            let out = b * self.gc_out_prev[l] + gain * (d - a * self.gc_in_prev[l]);
            self.gc_in_prev[l] = d;
            self.gc_out_prev[l] = out;
            self.disturbance[l] = out;
        }
    }

    /// Mean target of this step: as the IMC's, walking to the operating mean by at most half a
    /// move per step.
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
        let (n, m) = (self.model.zones(), self.model.lanes());
        check_input(input, out.len(), n, m)?;
        self.advance(input.applied_pct);
        if !self.roles_set || self.roles.as_slice() != input.roles {
            self.roles.copy_from_slice(input.roles);
            self.qp.set_roles(&self.roles).map_err(HoldReason::Solver)?;
            self.roles_set = true;
        }
        if let Err(e) = step_weights(
            &self.owner,
            &self.roles,
            input.lane_profile_pct,
            input.lane_valid,
            &mut self.weights,
        ) {
            // No usable residual this traverse: the observer runs on open loop.
            self.r_modes.fill(0.0);
            return Err(e);
        }
        self.residual(input.lane_profile_pct);
        self.compensate();
        let max_move = self.tuning.max_move_pct.unwrap_or(100.0);
        for j in 0..n {
            let u = input.applied_pct[j];
            (self.lo[j], self.hi[j]) = if self.roles[j].is_held() {
                (u - HELD_BAND_PCT, u + HELD_BAND_PCT)
            } else {
                ((u - max_move).max(0.0), (u + max_move).min(100.0))
            };
        }
        for l in 0..m {
            self.offset[l] = self.ss_offset[l] + self.disturbance[l];
        }
        let data = DenseQpData {
            weights: &self.weights,
            offset: &self.offset,
            lo: &self.lo,
            hi: &self.hi,
            u_ref: input.applied_pct,
            mean: self.mean_target(input.applied_pct),
        };
        let u = self.qp.solve(&data).map_err(HoldReason::Solver)?;
        for j in 0..n {
            out[j] = if self.roles[j].is_held() {
                input.applied_pct[j]
            } else {
                u[j].clamp(self.lo[j], self.hi[j])
            };
        }
        Ok(())
    }
}

impl CdController for Observer {
    fn step(&mut self, input: &ControlInput, out_pct: &mut [f64]) -> StepStatus {
        match self.try_step(input, out_pct) {
            Ok(()) => {
                self.last.copy_from_slice(out_pct);
                StepStatus::Updated
            }
            Err(reason) => hold(input, &self.last, out_pct, reason),
        }
    }

    /// Not predicted: the runtime does not run this controller, and its steady state would
    /// need the modes' disturbance states besides G_ss.
    fn predicted_two_sigma_pct(&self) -> Option<f64> {
        None
    }

    /// At rest at `applied_pct`: every mode's state at its steady state for those setpoints
    /// with no residual, x̃_k = (I − A_k)⁻¹ B_k ũ_k; G_c restarts from its next input.
    fn reset_to(&mut self, applied_pct: &[f64]) {
        for (j, u) in self.last.iter_mut().enumerate() {
            *u = sane_pct(applied_pct.get(j).copied().unwrap_or(50.0));
        }
        project(&self.model, &self.last, &mut self.u_modes);
        for k in 0..self.states.len() {
            self.states[k].copy_from(&self.rest_input[k]);
            self.states[k].scale_mut(self.u_modes[k]);
        }
        self.r_modes.fill(0.0);
        self.gc_primed.fill(false);
    }

    /// At rest at the applied setpoints *with the measured profile*: the observer is put in the
    /// steady state of Eq. 5.38 that explains the profile, x̃_k = (I − A_k)⁻¹(B_k ũ_k + K_k r_k)
    /// with the residual r_k = (y_k − g_k ũ_k) / (1 + h_k) that steady state leaves. Its first
    /// step then sees the disturbance y − G_ss u, as the IMC's does after the same reset, rather
    /// than (1 + h_k) times it (which the QP would chase up to the move limit, then undo). An
    /// input the step would refuse (lengths, values, too few valid lanes) leaves the plain reset.
    fn reset_to_measured(&mut self, input: &ControlInput) {
        self.reset_to(input.applied_pct);
        let (n, m) = (self.model.zones(), self.model.lanes());
        if check_input(input, n, n, m).is_err()
            || step_weights(
                &self.owner,
                input.roles,
                input.lane_profile_pct,
                input.lane_valid,
                &mut self.weights,
            )
            .is_err()
        {
            return;
        }
        // With the states at rest for u: residual = y − ŷ(u), r_modes its mode coordinates.
        self.residual(input.lane_profile_pct);
        for k in 0..self.states.len() {
            let one_plus_h = 1.0 + self.h_ss[k];
            // 1 + C(I − A)⁻¹K = det(I − A + KC) / det(I − A): zero only for an observer pole
            // at 1, which no eigenvalue region allows.
            let r0 = if one_plus_h.abs() > 1e-9 {
                self.r_modes[k] / one_plus_h
            } else {
                0.0
            };
            self.states[k].axpy(r0, &self.rest_gain[k], 1.0);
            self.r_modes[k] = r0;
        }
    }
}

/// ũ_k = v_kᵀ (u − u₀) for every mode.
fn project(model: &ObserverModel, applied: &[f64], out: &mut [f64]) {
    let v = &model.input_modes;
    for (k, o) in out.iter_mut().enumerate() {
        *o = (0..v.nrows())
            .map(|j| v[(j, k)] * (applied[j] - model.input_offset[j]))
            .sum();
    }
}
