//! The best steady state the actuators can reach for a known disturbance (offline).
//!
//! Same QP as the IMC's non-linear element (Eq. 5.8, [`super::qp`]) with d̂ the true disturbance,
//! the plant's own model, the box 0–100 %, the operating mean and bending limit, and no move
//! limit. Used as the yardstick "optimal 2σ". [`optimal_setpoints_for_response`] solves the
//! same problem for a measured dense response (the first-principles line's, from its truth log)
//! on [`super::dense_qp`].

use super::ZoneState;
use nalgebra::DMatrix;

use super::config::{ConfigError, ControlModel, ImcTuning};
use super::dense_qp::{DenseQp, DenseQpData};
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
    let (lo, hi, u_ref) = check_and_bounds(
        n,
        m,
        tuning,
        roles,
        held_pct,
        disturbance_pct,
        lane_valid,
        out_pct,
    )?;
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
    write_out(u, roles, held_pct, out_pct);
    Ok(())
}

/// As [`optimal_setpoints`] for a measured steady-state response: minimises
/// `‖W^½ (d + R (u − u_ref))‖₂` with `R` = `response` (lanes × zones, % of mean per %) and
/// `d` = `disturbance_pct` the profile at `reference_pct` on every zone. `owner` assigns lanes to
/// zones for W (give it the response's own zone centres); only its size and centres are used.
#[allow(clippy::too_many_arguments)]
pub fn optimal_setpoints_for_response(
    response: &DMatrix<f64>,
    reference_pct: f64,
    owner: &ControlModel,
    tuning: &ImcTuning,
    roles: &[ZoneState],
    held_pct: &[f64],
    disturbance_pct: &[f64],
    lane_valid: &[bool],
    out_pct: &mut [f64],
) -> Result<(), OptimalError> {
    tuning.validate()?;
    let (m, n) = response.shape();
    for (what, got, expected) in [
        ("model.zones", owner.zones, n),
        ("model.lanes", owner.lanes, m),
    ] {
        if got != expected {
            return Err(OptimalError::Length {
                what,
                got,
                expected,
            });
        }
    }
    let (lo, hi, u_ref) = check_and_bounds(
        n,
        m,
        tuning,
        roles,
        held_pct,
        disturbance_pct,
        lane_valid,
        out_pct,
    )?;
    let mut weights = vec![0.0; m];
    lane_weights(owner, roles, disturbance_pct, lane_valid, &mut weights);
    // y = d + R(u − u_ref·1) = R u + (d − R u_ref·1)
    let shift = response * nalgebra::DVector::from_element(n, reference_pct);
    let offset: Vec<f64> = (0..m)
        .map(|l| {
            if weights[l] > 0.0 {
                disturbance_pct[l] - shift[l]
            } else {
                0.0
            }
        })
        .collect();
    let mut qp = DenseQp::new(
        response.clone(),
        tuning.bending_limit_pct,
        tuning.max_iter,
        tuning.time_limit_ms / 1e3,
    )?;
    qp.set_roles(roles)?;
    let data = DenseQpData {
        weights: &weights,
        offset: &offset,
        lo: &lo,
        hi: &hi,
        u_ref: &u_ref,
        mean: tuning.operating_mean_pct,
    };
    let u = qp.solve(&data)?;
    write_out(u, roles, held_pct, out_pct);
    Ok(())
}

fn write_out(u: &[f64], roles: &[ZoneState], held_pct: &[f64], out_pct: &mut [f64]) {
    for (j, o) in out_pct.iter_mut().enumerate() {
        *o = if roles[j].is_held() {
            held_pct[j]
        } else {
            u[j].clamp(0.0, 100.0)
        };
    }
}

/// Checks the slices' lengths and the held values; the box (0–100 %, held zones pinned) and
/// the ρ reference per zone.
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn check_and_bounds(
    n: usize,
    m: usize,
    tuning: &ImcTuning,
    roles: &[ZoneState],
    held_pct: &[f64],
    disturbance_pct: &[f64],
    lane_valid: &[bool],
    out_pct: &[f64],
) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>), OptimalError> {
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
    Ok((lo, hi, u_ref))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The dense QP on kp·Gr must find what the banded QP finds on the same model: the two
    /// optimum paths agree where both apply.
    #[test]
    fn dense_response_optimum_equals_the_banded_one_on_the_same_model() {
        let model = ControlModel::thesis_49(0.5, 2);
        let (n, m) = (model.zones, model.lanes);
        let tuning = ImcTuning {
            operating_mean_pct: 50.0,
            max_move_pct: None,
            bending_limit_pct: Some(4.0),
            filter_beta: 0.5,
            max_iter: 200,
            time_limit_ms: 1e4,
        };
        let mut roles = vec![ZoneState::Auto; n];
        roles[0] = ZoneState::Edge;
        roles[n - 1] = ZoneState::Edge;
        roles[20] = ZoneState::Manual;
        let mut held = vec![tuning.operating_mean_pct; n];
        held[20] = 57.0;
        let d: Vec<f64> = (0..m)
            .map(|l| 1.5 * (l as f64 / 17.0).sin() + 0.5 * (l as f64 / 4.1).cos())
            .collect();
        let valid: Vec<bool> = (0..m).map(|l| l % 31 != 7).collect();
        let mut banded = vec![0.0; n];
        optimal_setpoints(&model, &tuning, &roles, &held, &d, &valid, &mut banded).unwrap();
        let response = model.gr() * model.kp;
        // The banded path reads d as the profile at u = 0; here d is given at u_ref.
        let reference = 50.0;
        let shift = &response * nalgebra::DVector::from_element(n, reference);
        let d_at_ref: Vec<f64> = d.iter().zip(shift.iter()).map(|(a, b)| a + b).collect();
        let mut dense = vec![0.0; n];
        optimal_setpoints_for_response(
            &response, reference, &model, &tuning, &roles, &held, &d_at_ref, &valid, &mut dense,
        )
        .unwrap();
        let worst = banded
            .iter()
            .zip(&dense)
            .fold(0.0f64, |w, (a, b)| w.max((a - b).abs()));
        assert!(worst < 1e-3, "largest difference {worst} %");
        assert_eq!(dense[20], 57.0);
        let mean = |u: &[f64]| {
            let auto: Vec<f64> = (0..n)
                .filter(|&j| !roles[j].is_held())
                .map(|j| u[j])
                .collect();
            auto.iter().sum::<f64>() / auto.len() as f64
        };
        assert!((mean(&dense) - tuning.operating_mean_pct).abs() < 1e-6);
        // A size that does not match the owner model is refused, naming it.
        let e = optimal_setpoints_for_response(
            &response.columns(0, n - 1).into_owned(),
            reference,
            &model,
            &tuning,
            &roles,
            &held,
            &d_at_ref,
            &valid,
            &mut dense,
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("`model.zones` has length {n}, expected {}", n - 1)
        );
    }
}
