//! The plant's line models: what thickness profile the film has at the gauge, given the die-bolt
//! heater outputs actually applied and the disturbances acting on the line.
//!
//! Two models share one interface ([`LineModel`]) so the plant can swap them by config:
//! - [`DieResponseLine`]: the industrial die response model of thesis Eq. 4.1–4.4, continuous in
//!   process time;
//! - the first-principles model of thesis chapters 3–4 (`line::fp`).

mod bolts;
mod delay;
mod die_response;
pub mod disturbance;
pub mod fp;

pub use die_response::{DieResponseLine, DieResponseParams};

use filmcd_core::truth::{TRUTH_VERSION, TrueResponse, TruthHeader};

use crate::scenario::ScenarioState;

/// A sheet the scanning gauge can measure: thickness at a CD position and process time.
pub trait SheetProfile {
    /// Width of the film at the gauge, in mm (CD position 0 is the feed-side edge).
    fn width_mm(&self) -> f64;
    /// Thickness in µm at CD position `cd_mm` and process time `t_s`. Off the sheet (outside
    /// `0..=width_mm`, or a non-finite position) there is no film: 0.
    fn thickness_um(&self, cd_mm: f64, t_s: f64) -> f64;
}

/// Why a [`LineModel::step`] was refused. The model's state is unchanged when this is returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    #[error("time step must be a finite number >= 0 s, got {0}")]
    BadTimeStep(f64),
    #[error("expected {expected} applied heater outputs (one per zone), got {got}")]
    WrongZoneCount { expected: usize, got: usize },
    #[error(
        "applied heater output of zone {zone} must be a finite percentage in 0..=100, got {value}"
    )]
    BadApplied { zone: usize, value: f64 },
}

/// Why a disturbance input was refused. The model's inputs are unchanged when this is returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    #[error("{name} multiplier must be a finite number in 0.5..=1.5, got {value}")]
    BadMultiplier { name: &'static str, value: f64 },
    #[error("stuck zone index {zone} is out of range (the line has {zones} zones)")]
    ZoneOutOfRange { zone: usize, zones: usize },
    #[error("{what} is not modelled by this line")]
    Unsupported { what: &'static str },
}

/// The interface the plant drives every cycle, whichever model is configured.
pub trait LineModel: SheetProfile + Send {
    /// Number of actuator zones N (die bolts).
    fn zones(&self) -> usize;
    /// Number of measurement lanes M.
    fn lanes(&self) -> usize;
    /// Process time reached so far, s.
    fn time_s(&self) -> f64;
    /// Advance the line by `dt_s` process seconds with the heater outputs `applied_pct` (one per
    /// zone, 0..=100 %) held constant over the step. Does not allocate.
    fn step(&mut self, dt_s: f64, applied_pct: &[f64]) -> Result<(), StepError>;
    /// The true thickness per lane (µm) at the gauge now, disturbances included. Fills the first
    /// `min(out.len(), lanes())` entries. Does not allocate.
    fn true_lane_profile_um(&self, out: &mut [f64]);
    /// The CD disturbance per lane in % of mean thickness (zero mean), i.e. what the actuators
    /// would have to cancel; used to compute the best achievable 2σ.
    fn true_disturbance_pct(&self) -> Vec<f64>;
    /// Heater output at which the sheet shows the CD disturbance alone (u_ref), %.
    fn reference_pct(&self) -> f64;
    /// The line's own steady-state response to the heater outputs, where it has a closed form.
    fn true_response(&self) -> TrueResponse;
    /// The truth log's header: what the line knows about itself and the runtime must not.
    fn truth_header(&self) -> TruthHeader {
        TruthHeader {
            version: TRUTH_VERSION,
            zones: self.zones(),
            lanes: self.lanes(),
            reference_pct: self.reference_pct(),
            disturbance_pct: self.true_disturbance_pct(),
            response: self.true_response(),
        }
    }
    /// Set the disturbance inputs: mass flow and fast-nip roll speed multipliers (1 = nominal) and
    /// the zones (0-based) whose bolts are stuck (they keep their last applied output).
    fn set_disturbances(
        &mut self,
        mass_flow: f64,
        speed: f64,
        stuck_zones: &[usize],
    ) -> Result<(), InputError>;
    /// The whole line's speed, casting drum and fast nip together, × the preset's (a grade
    /// change: same mass flow, so the film thickens as the line slows). Lines that have no
    /// speeds of their own refuse any but 1.
    fn set_line_speed(&mut self, multiplier: f64) -> Result<(), InputError> {
        if multiplier == 1.0 {
            Ok(())
        } else {
            Err(InputError::Unsupported {
                what: "grade-change",
            })
        }
    }
    /// Zones whose heater element is dead: it reports and applies its output, no heat reaches
    /// the die. Lines without it refuse any. Does not allocate.
    fn set_dead_elements(&mut self, dead_zones: &[usize]) -> Result<(), InputError> {
        if dead_zones.is_empty() {
            Ok(())
        } else {
            Err(InputError::Unsupported {
                what: "dead-element",
            })
        }
    }
    /// CD disturbance steps (zone, peak %) in force, each shaped like the zone's response.
    /// Lines without it refuse any step. Does not allocate.
    fn set_cd_steps(&mut self, steps: &[(usize, f64)]) -> Result<(), InputError> {
        if steps.is_empty() {
            Ok(())
        } else {
            Err(InputError::Unsupported { what: "cd-step" })
        }
    }
    /// Convenience: apply what a scenario says applies now to the line (not the gauge/CAN parts).
    fn apply_scenario(&mut self, state: &ScenarioState) -> Result<(), InputError> {
        self.set_line_speed(state.line_speed_multiplier)?;
        self.set_disturbances(
            state.mass_flow_multiplier,
            state.speed_multiplier,
            &state.stuck_zones,
        )?;
        self.set_dead_elements(&state.dead_zones)?;
        self.set_cd_steps(&state.cd_steps)
    }
}

/// Slowest and fastest line speed the models take, × the preset's: a grade change runs a line
/// at a third of its speed (SC1 → SC2, 0.316 ×).
pub(crate) const SLOWEST_SPEED: f64 = 0.3;
pub(crate) const FASTEST_SPEED: f64 = 1.5;

/// Check a speed multiplier (roll speeds, the whole line's).
pub(crate) fn check_speed(name: &'static str, value: f64) -> Result<(), InputError> {
    if value.is_finite() && (SLOWEST_SPEED..=FASTEST_SPEED).contains(&value) {
        Ok(())
    } else {
        Err(InputError::BadMultiplier { name, value })
    }
}

/// Check the multiplier inputs shared by all models (±50 % is far past any scenario).
pub(crate) fn check_multiplier(name: &'static str, value: f64) -> Result<(), InputError> {
    if value.is_finite() && (0.5..=1.5).contains(&value) {
        Ok(())
    } else {
        Err(InputError::BadMultiplier { name, value })
    }
}

/// Check a step's arguments against the model size, before anything is mutated.
pub(crate) fn check_step(dt_s: f64, applied_pct: &[f64], zones: usize) -> Result<(), StepError> {
    if !(dt_s.is_finite() && dt_s >= 0.0) {
        return Err(StepError::BadTimeStep(dt_s));
    }
    if applied_pct.len() != zones {
        return Err(StepError::WrongZoneCount {
            expected: zones,
            got: applied_pct.len(),
        });
    }
    for (zone, &value) in applied_pct.iter().enumerate() {
        if !(value.is_finite() && (0.0..=100.0).contains(&value)) {
            return Err(StepError::BadApplied { zone, value });
        }
    }
    Ok(())
}

/// Thickness at `cd_mm` interpolated linearly between lane centres (lanes are equal-width CD
/// sections of the sheet); flat beyond the outer lane centres; 0 off the sheet.
pub(crate) fn interpolate_lanes(profile_um: &[f64], width_mm: f64, cd_mm: f64) -> f64 {
    let lanes = profile_um.len();
    if lanes == 0 || !cd_mm.is_finite() || cd_mm < 0.0 || cd_mm > width_mm {
        return 0.0;
    }
    let pos = cd_mm / width_mm * lanes as f64 - 0.5;
    if pos <= 0.0 {
        return profile_um[0];
    }
    let i = pos.floor() as usize;
    if i + 1 >= lanes {
        return profile_um[lanes - 1];
    }
    let frac = pos - i as f64;
    profile_um[i] * (1.0 - frac) + profile_um[i + 1] * frac
}
