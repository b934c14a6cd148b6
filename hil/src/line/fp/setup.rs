//! Building the first-principles line: lane widths through the deformations and the tuning of
//! the heater gain kg (thesis §4.2.1).

use super::params::Deformation;
use super::state::{FirstPrinciplesLine, FpBuildError, edge_shape};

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
        let lanes = self.p.lanes;
        for u in 1..self.meshes.len() {
            let prev = self.widths[u - 1].clone();
            let next: Vec<f64> = match self.meshes[u - 1].unit.deformation {
                Deformation::None => prev,
                Deformation::ToeIn(toe) => prev.iter().map(|w| w * (1.0 - toe)).collect(),
                Deformation::SidewaysDraw => prev
                    .iter()
                    .map(|w| w * self.p.sideways_draw_ratio)
                    .collect(),
                Deformation::ForwardDraw {
                    width_ratio,
                    edge_extra,
                } => {
                    let shaped: Vec<f64> = (0..lanes)
                        .map(|j| prev[j] * (1.0 - edge_extra * edge_shape(j, lanes)))
                        .collect();
                    let scale = width_ratio * prev.iter().sum::<f64>() / shaped.iter().sum::<f64>();
                    shaped.iter().map(|w| w * scale).collect()
                }
            };
            self.widths[u] = next;
        }
    }

    pub(super) fn set_kg(&mut self, gr: &nalgebra::DMatrix<f64>, kg: f64) {
        self.kg = kg;
        let zones = self.p.zones;
        self.kg_gr
            .iter_mut()
            .enumerate()
            .for_each(|(i, g)| *g = kg * gr[(i / zones, i % zones)]);
    }
}
