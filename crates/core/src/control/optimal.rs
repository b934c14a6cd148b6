//! The best steady state the actuators can reach for a known disturbance (offline).
//!
//! Same QP as the IMC's non-linear element (Eq. 5.8, [`super::qp`]) with d̂ the true disturbance,
//! the plant's own model, the box 0–100 %, the operating mean and bending limit, and no move
//! limit. Used as the yardstick "optimal 2σ".

use super::ZoneState;
use super::config::{ConfigError, ControlModel, ImcTuning};
use super::lanes::lane_weights;
use super::qp::{CdQp, HELD_BAND_PCT, QpBuildError, QpData, SolverFailure};

/// Error of [`optimal_setpoints`].
#[derive(Debug, thiserror::Error)]
pub enum OptimalError {
    /// Invalid model or tuning.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A slice has the wrong length.
    #[error("`{what}` has length {got}, expected {expected}")]
    Length {
        /// Which slice.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The expected length.
        expected: usize,
    },
    /// A held value is outside 0–100 % or not finite.
    #[error("held setpoint of zone {zone} is {value}, outside 0..=100 %")]
    HeldOutOfRange {
        /// Zone.
        zone: usize,
        /// Value.
        value: f64,
    },
    /// No zone is automatic.
    #[error("no zone is in automatic")]
    NoAutoZones,
    /// QP construction failed.
    #[error(transparent)]
    Build(#[from] QpBuildError),
    /// The QP had no usable solution.
    #[error("QP solver: {0}")]
    Solver(#[from] SolverFailure),
}

/// Writes into `out_pct` (N) the setpoints minimising `‖W^½ (kp Gr u + d)‖₂` for the known
/// disturbance `disturbance_pct` (M), under 0 ≤ u ≤ 100, the mean of the automatic zones equal to
/// `tuning.operating_mean_pct` and `tuning.bending_limit_pct`. Non-automatic zones stay at
/// `held_pct`. W selects the valid lanes not over an edge zone. `tuning.max_move_pct` is ignored.
pub fn optimal_setpoints(
    model: &ControlModel,
    tuning: &ImcTuning,
    roles: &[ZoneState],
    held_pct: &[f64],
    disturbance_pct: &[f64],
    lane_valid: &[bool],
    out_pct: &mut [f64],
) -> Result<(), OptimalError> {
    model.validate()?;
    tuning.validate()?;
    let (n, m) = (model.zones, model.lanes);
    for (what, got, expected) in [
        ("roles", roles.len(), n),
        ("held_pct", held_pct.len(), n),
        ("disturbance_pct", disturbance_pct.len(), m),
        ("lane_valid", lane_valid.len(), m),
        ("out_pct", out_pct.len(), n),
    ] {
        if got != expected {
            return Err(OptimalError::Length {
                what,
                got,
                expected,
            });
        }
    }
    if roles.iter().all(|r| r.is_held()) {
        return Err(OptimalError::NoAutoZones);
    }
    let mut lo = vec![0.0; n];
    let mut hi = vec![100.0; n];
    let mut u_ref = vec![tuning.operating_mean_pct; n];
    for j in 0..n {
        if roles[j].is_held() {
            let v = held_pct[j];
            if !(0.0..=100.0).contains(&v) {
                return Err(OptimalError::HeldOutOfRange { zone: j, value: v });
            }
            (lo[j], hi[j], u_ref[j]) = (v - HELD_BAND_PCT, v + HELD_BAND_PCT, v);
        }
    }
    let mut weights = vec![0.0; m];
    lane_weights(model, roles, disturbance_pct, lane_valid, &mut weights);
    let dhat: Vec<f64> = disturbance_pct
        .iter()
        .zip(&weights)
        .map(|(d, w)| if *w > 0.0 { *d } else { 0.0 })
        .collect();
    let mut qp = CdQp::new(
        model,
        tuning.bending_limit_pct,
        tuning.max_iter,
        tuning.time_limit_ms / 1e3,
    )?;
    qp.set_roles(roles)?;
    let data = QpData {
        weights: &weights,
        dhat: &dhat,
        lo: &lo,
        hi: &hi,
        u_ref: &u_ref,
        mean: tuning.operating_mean_pct,
    };
    let u = qp.solve(&data)?;
    for j in 0..n {
        out_pct[j] = if roles[j].is_held() {
            held_pct[j]
        } else {
            u[j].clamp(0.0, 100.0)
        };
    }
    Ok(())
}
