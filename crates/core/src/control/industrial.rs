//! The industrial (Taylor–Duncan) controller of thesis §5.1.1, Eq. 5.3–5.7.
//!
//! `L_A(q^-1) u(t) = −L_B(q^-1) y(t)` with
//! `L_B = S K`, `S(q^-1) = β I + (1 − β) Γ q^-1`, `K = k kp^-1 (Grᵀ Gr + μ I)^-1 Grᵀ` (Eq. 5.6–5.7)
//! and `L_A = I − Γ q^-1 + k (1 − q^-d) g(q^-1) S(q^-1)` (Eq. 5.5).
//!
//! Two deliberate differences from the printed equations, both for reasons of sign and timing:
//! - the minus sign: the thesis' first-principles die has a negative gain (§4.2.1, a heater
//!   increase makes the film *thinner*), this crate's plant is `y = +kp Gr u`;
//! - the `(1 − β)Γ` part of the dead-time compensator carries the same `q^-1` as in L_B. With it
//!   the delayed terms cancel exactly on the nominal model (Smith predictor), giving
//!   `(I − Γq^-1 + k g S) u = −S K d`; as printed, a residual `(1 − β) k g q^-d (1 − q^-1)` term
//!   is left in the loop.
//!
//! As difference equations, with `p(t) = k g(q^-1) u(t)` per zone (`p = α p(t−1) + (1−α) k u`):
//! `e(t) = K y(t) + p(t) − p(t−d)`, `u(t) = Γ u(t−1) − β e(t) − (1 − β) Γ e(t−1)`. g has a
//! direct feed-through, so u(t) enters e(t); the step solves for it in closed form.
//!
//! Zones not in automatic are held; Γ is built over the automatic zones with a reflecting end
//! (the missing neighbour's γ/2 goes to the diagonal) so each row sums to one and smoothing does
//! not pull the ends towards zero, and K is the least-squares inverse over the automatic zones
//! and controlled lanes. A change of zone roles rebuilds K (an N×N factorisation, which
//! allocates): that happens only on the traverse where the roles change. The change of the
//! automatic zones is shifted to keep their mean constant (the line's fixed operating mean).
//!
//! The dead-time compensator carries the model the controller assumes: the profile shows
//! `kp Gr p(t−d)/k + d`, since `K kp Gr ≈ k I`. So the steady state for the new setpoints is
//! `kp Gr u(t) + d̂` with `d̂ = y − kp Gr p(t−d)/k` ([`CdController::predicted_two_sigma_pct`],
//! see `super::steady_state`).

// Loops over zones and lanes index several parallel buffers; a range reads clearer than zips.
#![allow(clippy::needless_range_loop)]

use nalgebra::{DMatrix, DVector};

use super::config::{ConfigError, ControlModel, IndustrialTuning};
use super::lanes::{controlled_lanes, step_weights};
use super::steady_state::SteadyState;
use super::{
    CdController, ControlInput, HoldReason, StepStatus, ZoneState, check_input, hold, sane_pct,
};

/// Error constructing an [`Industrial`].
#[derive(Debug, thiserror::Error)]
pub enum IndustrialBuildError {
    /// Invalid model or tuning.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// (GrᵀGr + μI) could not be factorised.
    #[error("GrᵀGr + μI is not positive definite")]
    Singular,
}

/// Taylor–Duncan industrial CD controller.
pub struct Industrial {
    model: ControlModel,
    tuning: IndustrialTuning,
    gr: DMatrix<f64>,
    k_gain: DMatrix<f64>,
    roles: Vec<ZoneState>,
    roles_set: bool,
    /// p(t−1) … p(t−d), ring of d rows of N; `ring_head` is t−1.
    p_hist: Vec<f64>,
    ring_head: usize,
    /// α p(t−1): p(t) without the u(t) term, completed with the applied u at the next step.
    p_pending: Vec<f64>,
    e_prev: Vec<f64>,
    primed: bool,
    /// Γ over the automatic zones: below, on and above the diagonal.
    gamma_lo: Vec<f64>,
    gamma_di: Vec<f64>,
    gamma_up: Vec<f64>,
    y_used: DVector<f64>,
    ky: DVector<f64>,
    e0: Vec<f64>,
    weights: Vec<f64>,
    last: Vec<f64>,
    /// kp·Gr, for the steady-state prediction.
    kp_gr: DMatrix<f64>,
    steady: SteadyState,
}

impl Industrial {
    /// Builds the controller at rest at 50 %; call [`CdController::reset_to`] before the first
    /// step.
    pub fn new(
        model: ControlModel,
        tuning: IndustrialTuning,
    ) -> Result<Self, IndustrialBuildError> {
        model.validate()?;
        tuning.validate()?;
        let (n, m, d) = (model.zones, model.lanes, model.delay);
        let gr = model.gr();
        let mut me = Self {
            tuning,
            k_gain: DMatrix::zeros(n, m),
            roles: vec![ZoneState::Auto; n],
            roles_set: false,
            p_hist: vec![0.0; n * d],
            ring_head: 0,
            p_pending: vec![0.0; n],
            e_prev: vec![0.0; n],
            primed: false,
            gamma_lo: vec![0.0; n],
            gamma_di: vec![1.0; n],
            gamma_up: vec![0.0; n],
            y_used: DVector::zeros(m),
            ky: DVector::zeros(n),
            e0: vec![0.0; n],
            weights: vec![0.0; m],
            last: vec![50.0; n],
            kp_gr: &gr * model.kp,
            steady: SteadyState::new(n, m),
            // Moved last: the fields above read them.
            gr,
            model,
        };
        let all_auto = vec![ZoneState::Auto; n];
        me.set_roles(&all_auto)
            .map_err(|_| IndustrialBuildError::Singular)?;
        me.reset_to(&vec![50.0; n]);
        Ok(me)
    }

    /// Rebuilds K (Eq. 5.7) and Γ for new zone roles. Allocates.
    fn set_roles(&mut self, roles: &[ZoneState]) -> Result<(), HoldReason> {
        let (n, m) = (self.model.zones, self.model.lanes);
        let auto: Vec<usize> = (0..n).filter(|&j| !roles[j].is_held()).collect();
        let mut lane_on = vec![false; m];
        controlled_lanes(&self.model, roles, &mut lane_on);
        let ga = DMatrix::from_fn(m, auto.len(), |lane, c| {
            if lane_on[lane] {
                self.gr[(lane, auto[c])]
            } else {
                0.0
            }
        });
        let h = ga.transpose() * &ga + DMatrix::identity(auto.len(), auto.len()) * self.tuning.mu;
        let chol = h.cholesky().ok_or(HoldReason::GainSingular)?;
        let ka = chol.solve(&ga.transpose()) * (self.tuning.k / self.model.kp);
        self.k_gain.fill(0.0);
        for (c, &j) in auto.iter().enumerate() {
            self.k_gain.row_mut(j).copy_from(&ka.row(c));
        }
        let g = self.tuning.gamma;
        for j in 0..n {
            let left = j > 0 && !roles[j - 1].is_held();
            let right = j + 1 < n && !roles[j + 1].is_held();
            self.gamma_lo[j] = if left { 0.5 * g } else { 0.0 };
            self.gamma_up[j] = if right { 0.5 * g } else { 0.0 };
            self.gamma_di[j] = 1.0 - self.gamma_lo[j] - self.gamma_up[j];
        }
        self.roles.copy_from_slice(roles);
        self.roles_set = true;
        Ok(())
    }

    /// (Γ v)_j over the automatic zones.
    fn gamma_apply(&self, v: &[f64], j: usize) -> f64 {
        let mut s = self.gamma_di[j] * v[j];
        if self.gamma_lo[j] != 0.0 {
            s += self.gamma_lo[j] * v[j - 1];
        }
        if self.gamma_up[j] != 0.0 {
            s += self.gamma_up[j] * v[j + 1];
        }
        s
    }

    fn try_step(&mut self, input: &ControlInput, out: &mut [f64]) -> Result<(), HoldReason> {
        let (n, d) = (self.model.zones, self.model.delay);
        check_input(input, out.len(), n, self.model.lanes)?;
        let (a, k, beta) = (self.model.alpha, self.tuning.k, self.tuning.beta);
        let c = (1.0 - a) * k;
        let applied = input.applied_pct;
        // Complete p(t−1) with the setpoints really applied, and push it.
        self.ring_head = (self.ring_head + d - 1) % d;
        for j in 0..n {
            let p = if self.primed {
                self.p_pending[j] + c * applied[j]
            } else {
                k * applied[j]
            };
            self.p_hist[self.ring_head * n + j] = p;
            if !self.primed {
                for row in 0..d {
                    self.p_hist[row * n + j] = p;
                }
            }
            self.p_pending[j] = a * p;
        }
        let was_primed = self.primed;
        self.primed = true;
        if !self.roles_set || self.roles.as_slice() != input.roles {
            self.set_roles(input.roles)?;
        }
        step_weights(
            &self.model,
            &self.roles,
            input.lane_profile_pct,
            input.lane_valid,
            &mut self.weights,
        )?;
        // Unusable lanes read as on target.
        for (lane, y) in self.y_used.iter_mut().enumerate() {
            *y = if self.weights[lane] > 0.0 {
                input.lane_profile_pct[lane]
            } else {
                0.0
            };
        }
        self.ky.gemv(1.0, &self.k_gain, &self.y_used, 0.0);
        let head = self.ring_head;
        let oldest = (head + d - 1) % d;
        for j in 0..n {
            let p1 = self.p_hist[head * n + j];
            // e(t) = e0 + c u(t); at d = 1, p(t − d) is p(t − 1).
            self.e0[j] = self.ky[j] + a * p1 - self.p_hist[oldest * n + j];
        }
        if !was_primed {
            // At rest before the first step: e(t−1) as the present error.
            for j in 0..n {
                self.e_prev[j] = self.e0[j] + c * applied[j];
            }
        }
        let mut sum_applied = 0.0;
        for j in 0..n {
            if self.roles[j].is_held() {
                out[j] = applied[j];
                continue;
            }
            let rhs = self.gamma_apply(applied, j)
                - beta * self.e0[j]
                - (1.0 - beta) * self.gamma_apply(&self.e_prev, j);
            out[j] = rhs / (1.0 + beta * c);
            if !out[j].is_finite() {
                return Err(HoldReason::NonFiniteOutput { zone: j });
            }
            sum_applied += applied[j];
        }
        shift_to_sum_within_range(&self.roles, out, sum_applied);
        for j in 0..n {
            self.e_prev[j] = self.e0[j] + c * out[j];
        }
        let p_delayed = &self.p_hist[oldest * n..(oldest + 1) * n];
        self.steady.predict(
            &self.kp_gr,
            out,
            |j| p_delayed[j] / k,
            input.lane_profile_pct,
            input.lane_valid,
        );
        Ok(())
    }
}

/// Shifts the automatic zones by one common amount so that, after clamping to 0–100 %, their
/// sum is `target_sum` (or as close as the bounds allow). The clamped sum is monotone in the
/// shift, so bisection finds it without allocating.
fn shift_to_sum_within_range(roles: &[ZoneState], out: &mut [f64], target_sum: f64) {
    let clamped_sum = |out: &[f64], s: f64| -> f64 {
        out.iter()
            .zip(roles)
            .filter(|(_, r)| !r.is_held())
            .map(|(o, _)| (o + s).clamp(0.0, 100.0))
            .sum()
    };
    let (mut lo, mut hi) = (-200.0, 200.0);
    for _ in 0..64 {
        let mid = 0.5 * (lo + hi);
        if clamped_sum(out, mid) < target_sum {
            lo = mid
        } else {
            hi = mid
        }
    }
    let shift = 0.5 * (lo + hi);
    for (o, r) in out.iter_mut().zip(roles) {
        if !r.is_held() {
            *o = (*o + shift).clamp(0.0, 100.0);
        }
    }
}

impl CdController for Industrial {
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
        for (j, l) in self.last.iter_mut().enumerate() {
            *l = sane_pct(applied_pct.get(j).copied().unwrap_or(50.0));
        }
        // The histories are filled from the applied setpoints on the next step.
        self.primed = false;
        self.steady.clear();
    }
}
