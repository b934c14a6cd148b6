//! The die-bolt heaters as both line models see them: a stuck bolt keeps its last applied output,
//! the outputs and the mass flow travel the die-to-gauge transport delay d, and the heater outputs
//! then pass the first-order lag of time constant τ (thesis §4.2.1; Eq. 5.1–5.2 made continuous
//! in process time).

use super::InputError;
use super::delay::DelayLine;

#[derive(Debug, Clone)]
pub(crate) struct DieBolts {
    /// Delay line on the N zone outputs plus the mass-flow multiplier (last channel).
    delay: DelayLine,
    /// State of the first-order lag per zone (delayed, filtered heater output, %).
    lagged: Vec<f64>,
    /// Last output each zone actually applied (what a stuck bolt keeps).
    last_applied: Vec<f64>,
    stuck: Vec<bool>,
    /// Dead elements: the heater reports and applies its output, but no heat reaches the die
    /// (a failed element or a mechanical fault): the die sees 0 % from then on, through the
    /// same delay and lag as any output change (thesis §6.5: the profile moves by the zone's
    /// whole output, wherever it sat, within a traverse or two of the failure).
    dead: Vec<bool>,
    /// Input of the delay this step: applied outputs (stuck zones held) and mass flow.
    input: Vec<f64>,
    time_constant_s: f64,
    /// Mass-flow multiplier that has reached the gauge (delayed; the lag is the die's, not the
    /// melt's).
    mass_flow_at_gauge: f64,
}

impl DieBolts {
    /// At rest: every zone has applied `reference_pct` for ever, at nominal mass flow.
    pub(crate) fn new(
        zones: usize,
        reference_pct: f64,
        time_constant_s: f64,
        delay_s: f64,
    ) -> Self {
        let mut input = vec![reference_pct; zones + 1];
        input[zones] = 1.0;
        Self {
            delay: DelayLine::new(delay_s, &input),
            lagged: vec![reference_pct; zones],
            last_applied: vec![reference_pct; zones],
            stuck: vec![false; zones],
            dead: vec![false; zones],
            input,
            time_constant_s,
            mass_flow_at_gauge: 1.0,
        }
    }

    /// Refuses a stuck zone index past the last zone.
    pub(crate) fn check_stuck(&self, stuck_zones: &[usize]) -> Result<(), InputError> {
        let zones = self.stuck.len();
        match stuck_zones.iter().find(|&&z| z >= zones) {
            Some(&zone) => Err(InputError::ZoneOutOfRange { zone, zones }),
            None => Ok(()),
        }
    }

    /// Makes exactly these zones stuck; nothing changes when one is out of range.
    pub(crate) fn set_stuck(&mut self, stuck_zones: &[usize]) -> Result<(), InputError> {
        self.check_stuck(stuck_zones)?;
        self.stuck.iter_mut().for_each(|s| *s = false);
        stuck_zones.iter().for_each(|&z| self.stuck[z] = true);
        Ok(())
    }

    /// Makes exactly these zones' elements dead; nothing changes when one is out of range.
    pub(crate) fn set_dead(&mut self, dead_zones: &[usize]) -> Result<(), InputError> {
        self.check_stuck(dead_zones)?;
        self.dead.iter_mut().for_each(|d| *d = false);
        dead_zones.iter().for_each(|&z| self.dead[z] = true);
        Ok(())
    }

    /// Takes the heater outputs applied from now (one per zone; a stuck zone keeps its last) and
    /// the mass-flow multiplier at the die. The caller has checked the length.
    pub(crate) fn apply(&mut self, applied_pct: &[f64], mass_flow: f64) {
        let zones = self.stuck.len();
        let held = self.last_applied.iter_mut().zip(&self.stuck);
        let inputs = applied_pct.iter().zip(&mut self.input).zip(&self.dead);
        for ((last, stuck), ((&applied, input), dead)) in held.zip(inputs) {
            if !stuck {
                *last = applied;
            }
            *input = if *dead { 0.0 } else { *last };
        }
        self.input[zones] = mass_flow;
    }

    /// Advances by `dt_s` with the inputs last applied held. Does not allocate.
    pub(crate) fn advance(&mut self, dt_s: f64) {
        let zones = self.stuck.len();
        let tau = self.time_constant_s;
        let lagged = &mut self.lagged;
        let mass_flow_at_gauge = &mut self.mass_flow_at_gauge;
        // Exact discretisation of τ·dx/dt = u_d − x over each segment of constant delayed input.
        self.delay.advance(dt_s, &self.input, |delayed, seg| {
            let keep = if tau > 0.0 { (-seg / tau).exp() } else { 0.0 };
            for (x, u) in lagged.iter_mut().zip(&delayed[..zones]) {
                *x = u + (*x - u) * keep;
            }
            *mass_flow_at_gauge = delayed[zones];
        });
    }

    /// The delayed, lagged heater output per zone, %.
    pub(crate) fn lagged(&self) -> &[f64] {
        &self.lagged
    }

    /// The lag states, for jumping to a steady state (the first-principles line's tuning and
    /// its settled disturbance).
    pub(crate) fn lagged_mut(&mut self) -> &mut [f64] {
        &mut self.lagged
    }

    pub(crate) fn mass_flow_at_gauge(&self) -> f64 {
        self.mass_flow_at_gauge
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stuck_zone_keeps_its_output_and_the_others_follow_after_the_delay() {
        let mut b = DieBolts::new(3, 50.0, 10.0, 5.0);
        assert!(b.set_stuck(&[3]).is_err());
        b.set_stuck(&[1]).unwrap();
        b.apply(&[60.0, 60.0, 40.0], 1.2);
        b.advance(4.9);
        assert_eq!(b.lagged(), &[50.0, 50.0, 50.0], "inside the delay");
        assert_eq!(b.mass_flow_at_gauge(), 1.0);
        b.advance(5.1);
        // 5 s past the delay, 1 − e^(−5/10) of the step has come through.
        let moved = 10.0 * (1.0 - (-0.5f64).exp());
        let l = b.lagged();
        assert!((l[0] - (50.0 + moved)).abs() < 1e-9, "{l:?}");
        assert_eq!(l[1], 50.0, "stuck zone moved");
        assert!((l[2] - (50.0 - moved)).abs() < 1e-9, "{l:?}");
        assert_eq!(b.mass_flow_at_gauge(), 1.2);
        // A dead element: the die sees 0 % from the next input on, after the delay.
        b.set_dead(&[0]).unwrap();
        b.apply(&[60.0, 60.0, 40.0], 1.2);
        b.advance(4.9);
        // Inside the delay it still follows its earlier step up, as zone 2 its step down.
        let l = b.lagged();
        assert!(((l[0] - 50.0) - (50.0 - l[2])).abs() < 1e-9, "{l:?}");
        b.advance(100.0);
        assert!(b.lagged()[0] < 0.5, "{:?}", b.lagged());
        assert!(b.set_dead(&[3]).is_err());
    }
}
