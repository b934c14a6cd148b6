//! Building the first-principles line: lane widths through the deformations and the tuning of
//! the heater gain kg (thesis §4.2.1).

use super::params::Deformation;
use super::state::{FirstPrinciplesLine, FpBuildError, edge_shape_with};

impl FirstPrinciplesLine {
    /// Set kg (Eq. 3.34) by secant steps on the steady final profile (thesis §4.2.1 tuned it by
    /// trial and error): +10 % on the middle zone → kp·10 % at its centre lane.
    pub(super) fn tune_kg(&mut self, gr: &nalgebra::DMatrix<f64>) -> Result<(), FpBuildError> {
        let zone = self.p.zones / 2;
        let c = self.p.lanes as f64 / self.p.zones as f64;
        let lane = (c * (zone as f64 + 1.0) - (c - 1.0) / 2.0 - 1.0).round() as usize;
        let target = self.p.die.kp * 10.0;
        // First guess: the heater row carries about a quarter of the column resistance.
        let mut kg = -self.p.die.kp / 100.0 * 4.0 / gr[(lane, zone)].max(1e-6);
        for _ in 0..6 {
            self.set_kg(gr, kg);
            self.bolts.lagged_mut().fill(self.p.die.reference_pct);
            self.settle();
            let base = self.profile_pct(lane);
            self.bolts.lagged_mut()[zone] += 10.0;
            self.settle();
            let moved = self.profile_pct(lane);
            let response = moved - base;
            if !(response.is_finite() && response.abs() > 1e-9) {
                return Err(FpBuildError::Tuning(format!(
                    "no response to the heaters (kg {kg})"
                )));
            }
            kg *= target / response;
            if ((response - target) / target).abs() < 1e-4 {
                break;
            }
        }
        self.set_kg(gr, kg);
        self.bolts.lagged_mut().fill(self.p.die.reference_pct);
        Ok(())
    }

    /// Entry widths of every unit from the casting widths through the deformations (the
    /// sideways draw starts at its uniform strain and is solved in `march`).
    pub(super) fn init_widths(&mut self) {
        for u in 1..self.meshes.len() {
            self.entry_widths(u);
        }
    }

    /// After a speed change: the entry widths up to the stenter's (the forward draw's neck-in
    /// follows the draw ratio); the sideways draw's own solution then carries them on. Does not
    /// allocate.
    pub(super) fn refresh_draw_widths(&mut self) {
        for u in 1..=self.sd_index {
            self.entry_widths(u);
        }
    }

    /// The entry widths of unit `u` from those of unit `u − 1` and its deformation, in place.
    fn entry_widths(&mut self, u: usize) {
        let lanes = self.p.lanes;
        let draw = self.draw_ratio();
        let nominal = self.p.fast_speed_m_s / self.p.slow_speed_m_s;
        let (before, after) = self.widths.split_at_mut(u);
        let (prev, next) = (&before[u - 1], &mut after[0]);
        match self.meshes[u - 1].unit.deformation {
            Deformation::None => next.copy_from_slice(prev),
            Deformation::ToeIn(toe) => {
                for (n, p) in next.iter_mut().zip(prev) {
                    *n = p * (1.0 - toe);
                }
            }
            Deformation::SidewaysDraw => {
                for (n, p) in next.iter_mut().zip(prev) {
                    *n = p * self.p.sideways_draw_ratio;
                }
            }
            Deformation::ForwardDraw {
                width_ratio,
                edge_extra,
            } => {
                // The edges' extra narrowing follows the draw; the sheet's overall width ratio
                // stays the preset's (the edges give up what the middle keeps, thesis Table
                // 4.3: a speed step leaves the final temperature alone).
                let edge_extra = edge_extra * neck_in_scale(draw, nominal);
                let reach = self.p.draw_neck_in_reach;
                for (j, (n, p)) in next.iter_mut().zip(prev).enumerate() {
                    *n = p * (1.0 - edge_extra * edge_shape_with(j, lanes, reach));
                }
                let scale = width_ratio * prev.iter().sum::<f64>() / next.iter().sum::<f64>();
                next.iter_mut().for_each(|w| *w *= scale);
            }
        }
    }

    pub(super) fn set_kg(&mut self, gr: &nalgebra::DMatrix<f64>, kg: f64) {
        self.kg = kg;
        self.kg_gr = super::gain::DieGain::new(gr, kg);
    }
}

/// How much of the preset's forward-draw neck-in a draw ratio gives (1 at the preset's). Thesis
/// Eq. 3.40 takes η from experiments; its dependence on the draw follows the free edges of the
/// draw gap: a free edge is drawn uniaxially, narrowing by DR^(−1/2), while the sheet's middle,
/// held wide by its neighbours, is drawn in planar extension and keeps its width. The neck-in's
/// depth thus scales with 1 − DR^(−1/2): a slower fast nip (less draw) necks in less.
pub(crate) fn neck_in_scale(draw: f64, nominal_draw: f64) -> f64 {
    let depth = |dr: f64| 1.0 - dr.max(1.0).powf(-0.5);
    let d0 = depth(nominal_draw);
    if d0 > 0.0 { depth(draw) / d0 } else { 1.0 }
}
