//! Cross-directional (CD) controllers of thesis chapter 5 (Hur 2010).
//!
//! Three controllers share one interface ([`CdController`]):
//! - [`Industrial`]: the Taylor–Duncan industrial controller of §5.1.1 (Eq. 5.3–5.7), a spatially
//!   smoothed integral law with a dead-time compensator, run as difference equations;
//! - [`Imc`]: the model-based IMC controller of §5.1.2 (Fig. 5.1, Eq. 5.8) with the dynamic
//!   compensator of §5.2.2 (Eq. 5.28–5.34) and a constrained QP (clarabel) as its non-linear
//!   element;
//! - [`Observer`]: the observer-based IMC of §5.2 (Eq. 5.9–5.39), an observer with an
//!   eigenstructure-assigned gain on the CD-structured model and the steady-state QP of Eq. 5.39.
//!
//! All are driven once per new valid traverse with the measured lane profile in % deviation from
//! the mean (Eq. 4.3) and return the zone setpoints in % (0–100). The plant convention is
//! `y = +kp·Gr·u` (more heater → thicker), so all close a negative-feedback loop.
//!
//! Nothing here allocates per traverse once constructed, except when the zone roles change (the
//! industrial gain matrix is refactored then; see [`Industrial`]).

mod config;
mod dense_qp;
mod imc;
mod industrial;
mod kind;
mod lanes;
pub mod observer;
mod optimal;
mod qp;
pub mod schedule;
mod steady_state;

/// The zone state the controllers are stepped with (held zones are not moved).
pub use crate::zone::ZoneState;
pub use config::{ConfigError, ControlModel, ImcTuning, IndustrialTuning, ModelSection};
pub use imc::{Imc, ImcBuildError};
pub use industrial::{Industrial, IndustrialBuildError};
pub use kind::ControllerKind;
pub use lanes::{controlled_lanes, owner_zone, two_sigma};
pub use observer::{Observer, ObserverBuildError, ObserverModel};
pub use optimal::{OptimalError, optimal_setpoints, optimal_setpoints_for_response};
pub use qp::SolverFailure;
pub use schedule::{ModelSchedule, ScheduleError, SchedulePoint};

/// One traverse worth of input to a controller.
#[derive(Debug, Clone, Copy)]
pub struct ControlInput<'a> {
    /// Measured profile, % deviation from the full-scan mean (Eq. 4.3), one value per lane (M).
    pub lane_profile_pct: &'a [f64],
    /// Lanes that may be used; invalid (or non-finite) lanes get weight 0 in the fit.
    pub lane_valid: &'a [bool],
    /// Setpoints applied since the previous step (%), one per zone (N). Manual zones carry the
    /// operator's value here.
    pub applied_pct: &'a [f64],
    /// Role of each zone (N).
    pub roles: &'a [ZoneState],
}

/// Outcome of a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepStatus {
    /// `out_pct` holds new setpoints.
    Updated,
    /// `out_pct` holds the applied setpoints unchanged; the caller keeps the last setpoints.
    Held(HoldReason),
}

/// Why a step held the setpoints.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum HoldReason {
    /// An input slice or the output slice has the wrong length.
    #[error("input `{what}` has length {got}, expected {expected}")]
    InputLength {
        /// Which slice.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The configured length.
        expected: usize,
    },
    /// An applied setpoint is NaN, infinite or outside 0–100 %.
    #[error("applied setpoint of zone {zone} is {value}, outside 0..=100 %")]
    AppliedOutOfRange {
        /// Zone index (0-based).
        zone: usize,
        /// The offending value.
        value: f64,
    },
    /// Too few usable lanes to fit the profile.
    #[error("only {valid} of {controlled} controlled lanes are valid (need {needed})")]
    TooFewValidLanes {
        /// Usable lanes.
        valid: usize,
        /// Lanes not over an edge zone.
        controlled: usize,
        /// Minimum required.
        needed: usize,
    },
    /// No zone is in automatic.
    #[error("no zone is in automatic")]
    NoAutoZones,
    /// The QP solver did not return a usable solution.
    #[error("QP solver: {0}")]
    Solver(SolverFailure),
    /// The controller's gain could not be rebuilt for the new zone roles.
    #[error("controller gain for the new zone roles is singular")]
    GainSingular,
    /// The computed setpoints were not finite (never output).
    #[error("computed setpoint of zone {zone} is not finite")]
    NonFiniteOutput {
        /// Zone index (0-based).
        zone: usize,
    },
}

/// The interface both controllers implement.
pub trait CdController {
    /// Compute the next setpoints from one new valid traverse. `out_pct` (N) always receives
    /// finite setpoints within 0–100 %: new ones on `Updated`, `applied_pct` on `Held`.
    fn step(&mut self, input: &ControlInput, out_pct: &mut [f64]) -> StepStatus;

    /// Bumpless (re)start from the setpoints currently applied: the controller's history and
    /// model state are set as if the line had been at rest at `applied_pct`. Values that are not
    /// finite are read as 0 and the rest clamped to 0–100 %.
    fn reset_to(&mut self, applied_pct: &[f64]);

    /// CD 2σ (%) of the profile the controller's model predicts at steady state for the
    /// setpoints of the last step, over the lanes of the lane map's filtered 2σ (see
    /// `steady_state`): the model's prediction, not a measurement. `None` before the first
    /// step, after a held step or a reset, and where the controller's model gives none.
    fn predicted_two_sigma_pct(&self) -> Option<f64>;

    /// Bumpless (re)start from the setpoints in force and the traverse last measured with them
    /// (`input`; its `lane_profile_pct`, `lane_valid`, `applied_pct` and `roles`). A controller
    /// whose state estimates the disturbance takes that estimate from the profile, so its first
    /// step continues from where the previous controller left the line instead of rebuilding
    /// the estimate from zero. Default: [`CdController::reset_to`] the applied setpoints.
    fn reset_to_measured(&mut self, input: &ControlInput) {
        self.reset_to(input.applied_pct);
    }
}

/// Checks the slice lengths and applied setpoints common to both controllers.
pub(crate) fn check_input(
    input: &ControlInput,
    out_len: usize,
    zones: usize,
    lanes: usize,
) -> Result<(), HoldReason> {
    let lengths = [
        ("lane_profile_pct", input.lane_profile_pct.len(), lanes),
        ("lane_valid", input.lane_valid.len(), lanes),
        ("applied_pct", input.applied_pct.len(), zones),
        ("roles", input.roles.len(), zones),
        ("out_pct", out_len, zones),
    ];
    for (what, got, expected) in lengths {
        if got != expected {
            return Err(HoldReason::InputLength {
                what,
                got,
                expected,
            });
        }
    }
    for (zone, &value) in input.applied_pct.iter().enumerate() {
        if !(0.0..=100.0).contains(&value) {
            return Err(HoldReason::AppliedOutOfRange { zone, value });
        }
    }
    Ok(())
}

/// Fills the output for a hold: the applied setpoint where it is a valid value, else the
/// controller's own last setpoint `last` (always finite and in range).
pub(crate) fn hold(
    input: &ControlInput,
    last: &[f64],
    out_pct: &mut [f64],
    reason: HoldReason,
) -> StepStatus {
    for (i, o) in out_pct.iter_mut().enumerate() {
        let applied = input.applied_pct.get(i).copied().unwrap_or(f64::NAN);
        *o = if (0.0..=100.0).contains(&applied) {
            applied
        } else {
            last.get(i).copied().unwrap_or(0.0)
        };
    }
    StepStatus::Held(reason)
}

/// Sanitises a reset vector element (see [`CdController::reset_to`]).
pub(crate) fn sane_pct(v: f64) -> f64 {
    if v.is_finite() {
        v.clamp(0.0, 100.0)
    } else {
        0.0
    }
}
