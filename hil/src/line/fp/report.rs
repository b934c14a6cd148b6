//! What the first-principles line reports for tests and plots: mass flow out and the mean W
//! and T at each unit's exit (the quantities of thesis Table 4.3).

use super::params::FpParams;
use super::state::FirstPrinciplesLine;

impl FirstPrinciplesLine {
    /// Mass flow leaving the line (Σ W·v·width at the last exit), kg/s.
    pub fn mass_flow_out_kg_s(&self) -> f64 {
        let last = self.meshes.len() - 1;
        let (w, _) = self.meshes[last].exit();
        let v = self.speed(self.meshes[last].unit.speed);
        w.iter()
            .zip(&self.widths[last])
            .map(|(w, b)| w * v * b)
            .sum()
    }

    /// Mean basis weight (kg/m²) and temperature (°C) at the exits of the units of thesis
    /// Table 4.3: Cast, PH, FD, Cool, ST1, ST2, ST3.
    pub fn location_means(&self) -> [(f64, f64); 7] {
        FpParams::LOCATIONS.map(|name| {
            let mesh = self.meshes.iter().find(|m| m.unit.name == name);
            mesh.map_or((f64::NAN, f64::NAN), |m| {
                let (w, t) = m.exit();
                let n = w.len() as f64;
                (w.iter().sum::<f64>() / n, t.iter().sum::<f64>() / n)
            })
        })
    }

    /// Mean basis weight (kg/m²) and temperature (°C) at the exit of every unit, in process
    /// order, with the unit's name (for plots and diagnostics; allocates).
    pub fn unit_exit_means(&self) -> Vec<(&'static str, f64, f64)> {
        self.meshes
            .iter()
            .map(|m| {
                let (w, t) = m.exit();
                let n = w.len() as f64;
                (
                    m.unit.name,
                    w.iter().sum::<f64>() / n,
                    t.iter().sum::<f64>() / n,
                )
            })
            .collect()
    }
}
