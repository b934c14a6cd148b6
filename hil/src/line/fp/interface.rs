//! The first-principles line behind the plant's common interface ([`SheetProfile`] for the
//! gauge, [`LineModel`] for the plant loop).

use filmcd_core::truth::TrueResponse;

use super::response::{RESPONSE_STEP_PCT, peak_lane};
use super::state::FirstPrinciplesLine;
use crate::line::{InputError, LineModel, SheetProfile, StepError};

impl SheetProfile for FirstPrinciplesLine {
    fn width_mm(&self) -> f64 {
        self.edges_mm().last().copied().unwrap_or(0.0)
    }

    /// Lane thickness at `cd_mm` (piecewise constant over each lane's current width).
    fn thickness_um(&self, cd_mm: f64, _t_s: f64) -> f64 {
        let edges = self.edges_mm();
        let width = edges.last().copied().unwrap_or(0.0);
        if !cd_mm.is_finite() || cd_mm < 0.0 || cd_mm > width {
            return 0.0;
        }
        let lane = edges.partition_point(|&e| e <= cd_mm).saturating_sub(1);
        self.profile()
            .get(lane.min(self.profile().len() - 1))
            .copied()
            .unwrap_or(0.0)
    }
}

impl LineModel for FirstPrinciplesLine {
    fn zones(&self) -> usize {
        self.params().zones
    }

    fn lanes(&self) -> usize {
        self.params().lanes
    }

    fn time_s(&self) -> f64 {
        self.process_time_s()
    }

    fn step(&mut self, dt_s: f64, applied_pct: &[f64]) -> Result<(), StepError> {
        crate::line::check_step(dt_s, applied_pct, self.params().zones)?;
        self.advance(dt_s, applied_pct);
        Ok(())
    }

    fn true_lane_profile_um(&self, out: &mut [f64]) {
        for (o, p) in out.iter_mut().zip(self.profile()) {
            *o = *p;
        }
    }

    /// The final profile (% of mean) the line would settle to with every heater at the
    /// reference output, under the current inputs: what the actuators have to cancel.
    fn true_disturbance_pct(&self) -> Vec<f64> {
        let mut at_rest = self.clone();
        at_rest.settle_at_reference();
        let p = at_rest.profile();
        let mean = p.iter().sum::<f64>() / p.len() as f64;
        p.iter().map(|h| (h - mean) / mean * 100.0).collect()
    }

    fn reference_pct(&self) -> f64 {
        self.params().die.reference_pct
    }

    /// The die flow network, draws and stenter give no closed form: the response is measured
    /// on the line itself, by finite differences of its steady state around the reference
    /// outputs (`fp/response.rs`).
    fn true_response(&self) -> TrueResponse {
        let gain = self.steady_state_response(RESPONSE_STEP_PCT);
        let zone_centres = gain.iter().map(|c| peak_lane(c)).collect();
        TrueResponse::SteadyState {
            step_pct: RESPONSE_STEP_PCT,
            gain,
            zone_centres,
        }
    }

    fn set_disturbances(
        &mut self,
        mass_flow: f64,
        speed: f64,
        stuck_zones: &[usize],
    ) -> Result<(), InputError> {
        // Checked first: a refused input leaves the line as it was.
        self.bolts.check_stuck(stuck_zones)?;
        let inputs = super::FpInputs {
            mass_flow,
            fast_speed: speed * self.line_speed,
            ..self.inputs()
        };
        self.set_inputs(inputs)?;
        self.bolts.set_stuck(stuck_zones)
    }

    /// Both roll speeds move together: the draw ratio, and so the neck-in, stay the same.
    fn set_line_speed(&mut self, multiplier: f64) -> Result<(), InputError> {
        crate::line::check_speed("line speed", multiplier)?;
        if multiplier == self.line_speed {
            return Ok(());
        }
        let k = multiplier / self.line_speed;
        let now = self.inputs();
        self.set_inputs(super::FpInputs {
            slow_speed: now.slow_speed * k,
            fast_speed: now.fast_speed * k,
            ..now
        })?;
        self.line_speed = multiplier;
        Ok(())
    }
}
