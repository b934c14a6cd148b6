//! The first-principles line's state and its step (see the module docs of `line::fp`).

use filmcd_core::response::SpatialResponse;

use super::die::DieNetwork;
use super::draw::SidewaysDraw;
use super::gain::DieGain;
use super::mesh::{Material, Mesh};
use super::params::{Deformation, FpParams, SpeedGroup};
use crate::line::bolts::DieBolts;
use crate::line::disturbance::{CdDisturbanceParams, cd_disturbance_pct};
use crate::line::{FASTEST_SPEED, InputError, check_multiplier, check_speed};

/// Operating inputs the step tests of thesis Table 4.3 move (multipliers: 1 = the preset).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FpInputs {
    pub mass_flow: f64,
    /// Casting drum / slow-nip speed.
    pub slow_speed: f64,
    /// Fast-nip / stenter speed.
    pub fast_speed: f64,
    pub sideways_draw: f64,
    pub melt_c: f64,
    pub preheat_roll_c: f64,
    pub cooling_roll_c: f64,
}

/// Why the first-principles line could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FpBuildError {
    #[error(
        "the line needs at least 2 lanes and 1 zone, with lanes >= zones (got {lanes} lanes, {zones} zones)"
    )]
    Size { lanes: usize, zones: usize },
    #[error("the line must start with the casting drum and contain a sideways draw")]
    Layout,
    #[error(
        "unit {unit:?}: its residence at the fastest speed (1.5x) must exceed the MD step \
         {step_s} s, got {residence_s} s (use a smaller md_step_s)"
    )]
    MdStep {
        unit: &'static str,
        residence_s: f64,
        step_s: f64,
    },
    #[error("tuning the heater gain kg failed: {0}")]
    Tuning(String),
}

#[derive(Debug, Clone)]
pub struct FirstPrinciplesLine {
    pub(super) p: FpParams,
    pub(super) inputs: FpInputs,
    /// kg·Gr (lanes × zones): relative viscosity-factor change per % (Eq. 3.34, 4.5), banded.
    pub(super) kg_gr: DieGain,
    /// Per zone: lagged heater output − reference, % (the die step's input).
    pub(super) zone_dev: Vec<f64>,
    pub(super) kg: f64,
    pub(super) die: DieNetwork,
    /// Stuck bolts, transport delay and heater lag.
    pub(super) bolts: DieBolts,
    pub(super) delta_f: Vec<f64>,
    pub(super) lip_mass: Vec<f64>,
    pub(super) inlet_pa: f64,
    pub(super) meshes: Vec<Mesh>,
    /// Lane widths at each unit's entry, m.
    pub(super) widths: Vec<Vec<f64>>,
    pub(super) draw: SidewaysDraw,
    pub(super) sd_index: usize,
    pub(super) material: Material,
    pub(super) w_in: Vec<f64>,
    pub(super) t_in: Vec<f64>,
    pub(super) scratch: Vec<f64>,
    pub(super) profile_um: Vec<f64>,
    /// Lane edges across the gauge, mm (lanes + 1).
    pub(super) edges_mm: Vec<f64>,
    pub(super) pending_s: f64,
    pub(super) t_s: f64,
    /// The whole line's speed multiplier (`set_line_speed`), in the roll speeds of `inputs`.
    pub(super) line_speed: f64,
}

impl FirstPrinciplesLine {
    /// Build the line in steady state at the reference setpoints, with kg tuned so that +10 % on
    /// one zone gives kp·10 % at its lane in the final profile. `seed` draws the lip-gap error
    /// (2σ `lip_error_pct` % of the column resistance; 0 for a perfect die).
    pub fn new(p: FpParams, lip_error_pct: f64, seed: u64) -> Result<Self, FpBuildError> {
        let (zones, lanes) = (p.zones, p.lanes);
        if lanes < 2 || zones == 0 || lanes < zones {
            return Err(FpBuildError::Size { lanes, zones });
        }
        let sd_index = p
            .units
            .iter()
            .position(|u| u.deformation == Deformation::SidewaysDraw);
        let (Some(sd_index), Some("cast")) = (sd_index, p.units.first().map(|u| u.name)) else {
            return Err(FpBuildError::Layout);
        };
        // A parcel must not cross a whole unit within one MD step (mesh.rs hands on at most
        // one unit boundary per parcel and step).
        for u in &p.units {
            let residence_s = u.length_m / (nominal_speed(&p, u.speed) * FASTEST_SPEED);
            if residence_s.partial_cmp(&p.md_step_s) != Some(std::cmp::Ordering::Greater) {
                return Err(FpBuildError::MdStep {
                    unit: u.name,
                    residence_s,
                    step_s: p.md_step_s,
                });
            }
        }
        let cd = CdDisturbanceParams {
            amplitude_pct: lip_error_pct,
            modes: 8,
            edge_pct: 0.0,
            edge_width_mm: 0.0,
        };
        let gap_error: Vec<f64> = cd_disturbance_pct(lanes, 1.0, &cd, seed)
            .iter()
            .map(|e| e / 100.0)
            .collect();
        let die = DieNetwork::new(
            &p.die,
            lanes,
            &gap_error,
            p.mass_flow_kg_s / p.die.melt_density,
        );
        let spatial = SpatialResponse {
            zones,
            lanes,
            lanes_per_zone: lanes as f64 / zones as f64,
            sigma2: p.die.sigma2,
            centre_offset: -(lanes as f64 / zones as f64 - 1.0) / 2.0,
        };
        let gr = spatial.gr();
        let meshes: Vec<Mesh> = p
            .units
            .iter()
            .map(|u| Mesh::new(u.clone(), lanes, nominal_speed(&p, u.speed), p.md_step_s))
            .collect();
        let cast_widths = cast_lane_widths(&p);
        let inputs = FpInputs {
            mass_flow: 1.0,
            slow_speed: 1.0,
            fast_speed: 1.0,
            sideways_draw: 1.0,
            melt_c: p.melt_c,
            preheat_roll_c: roll_c(&p, "pre-heat"),
            cooling_roll_c: roll_c(&p, "cooling"),
        };
        let mut line = Self {
            inputs,
            kg_gr: DieGain::new(&gr, 1.0),
            zone_dev: vec![0.0; zones],
            kg: 0.0,
            die,
            bolts: DieBolts::new(
                zones,
                p.die.reference_pct,
                p.die.time_constant_s,
                p.die.delay_s,
            ),
            delta_f: vec![0.0; lanes],
            lip_mass: vec![0.0; lanes],
            inlet_pa: 0.0,
            widths: vec![cast_widths; p.units.len()],
            draw: SidewaysDraw::new(p.stress_strain, lanes, p.sideways_draw_ratio),
            sd_index,
            material: Material {
                density: p.film_density,
                conductivity: p.conductivity,
                glass_c: p.glass_c,
            },
            meshes,
            w_in: vec![0.0; lanes],
            t_in: vec![0.0; lanes],
            scratch: vec![0.0; lanes],
            profile_um: vec![0.0; lanes],
            edges_mm: vec![0.0; lanes + 1],
            pending_s: 0.0,
            t_s: 0.0,
            line_speed: 1.0,
            p,
        };
        line.init_widths();
        line.tune_kg(&gr)?;
        line.settle();
        Ok(line)
    }

    pub(super) fn profile_pct(&self, lane: usize) -> f64 {
        let mean = self.profile_um.iter().sum::<f64>() / self.profile_um.len() as f64;
        (self.profile_um[lane] - mean) / mean * 100.0
    }

    /// The tuned heater gain kg, relative change of ξ per % (negative: more heat, less resistance).
    pub fn kg(&self) -> f64 {
        self.kg
    }
    /// Die-lip mass flow per lane, kg/s.
    pub fn lip_mass_flow(&self) -> &[f64] {
        &self.lip_mass
    }
    /// Die inlet gauge pressure, Pa.
    pub fn inlet_pressure_pa(&self) -> f64 {
        self.inlet_pa
    }
    pub fn inputs(&self) -> FpInputs {
        self.inputs
    }
    /// Times the sideways-draw solve kept its last solution.
    pub fn draw_failures(&self) -> u64 {
        self.draw.failures
    }

    /// Change the operating inputs (Table 4.3 step tests). Refused unless every value is finite
    /// and multipliers lie in 0.5..=1.5; temperatures in 0..=400 °C.
    pub fn set_inputs(&mut self, inputs: FpInputs) -> Result<(), InputError> {
        check_multiplier("mass flow", inputs.mass_flow)?;
        check_speed("casting speed", inputs.slow_speed)?;
        check_speed("fast-nip roll speed", inputs.fast_speed)?;
        check_multiplier("sideways draw", inputs.sideways_draw)?;
        for (name, v) in [
            ("melt", inputs.melt_c),
            ("pre-heat roll", inputs.preheat_roll_c),
            ("cooling roll", inputs.cooling_roll_c),
        ] {
            if !(v.is_finite() && (0.0..=400.0).contains(&v)) {
                return Err(InputError::BadMultiplier { name, value: v });
            }
        }
        let draw_changed = (inputs.fast_speed / inputs.slow_speed)
            != (self.inputs.fast_speed / self.inputs.slow_speed);
        self.inputs = inputs;
        if draw_changed {
            self.refresh_draw_widths();
        }
        for m in self.meshes.iter_mut() {
            if let Some(r) = m.unit.roll.as_mut() {
                match m.unit.name {
                    "pre-heat" => r.water_c = inputs.preheat_roll_c,
                    "cooling" => r.water_c = inputs.cooling_roll_c,
                    _ => {}
                }
            }
        }
        Ok(())
    }

    /// Forward draw ratio: fast-nip over slow-nip speed under the current inputs.
    pub fn draw_ratio(&self) -> f64 {
        self.speed_of(SpeedGroup::Fast) / self.speed_of(SpeedGroup::Slow)
    }

    pub(super) fn speed(&self, group: SpeedGroup) -> f64 {
        self.speed_of(group)
    }

    /// Line speed of a speed group under the current inputs, m/s.
    pub(super) fn speed_of(&self, group: SpeedGroup) -> f64 {
        match group {
            SpeedGroup::Slow => self.p.slow_speed_m_s * self.inputs.slow_speed,
            SpeedGroup::Fast => self.p.fast_speed_m_s * self.inputs.fast_speed,
        }
    }

    pub fn params(&self) -> &FpParams {
        &self.p
    }
    pub(crate) fn edges_mm(&self) -> &[f64] {
        &self.edges_mm
    }
    /// Final thickness per lane, µm.
    pub fn profile(&self) -> &[f64] {
        &self.profile_um
    }
    pub(crate) fn process_time_s(&self) -> f64 {
        self.t_s
    }
    pub(crate) fn settle_at_reference(&mut self) {
        self.bolts.lagged_mut().fill(self.p.die.reference_pct);
        self.settle();
    }

    /// Advance by `dt_s` in MD steps of `md_step_s` (a remainder waits for the next call).
    /// Arguments are checked by the caller. Does not allocate.
    pub(crate) fn advance(&mut self, dt_s: f64, applied_pct: &[f64]) {
        self.bolts.apply(applied_pct, self.inputs.mass_flow);
        self.t_s += dt_s;
        self.pending_s += dt_s;
        let h = self.p.md_step_s;
        while self.pending_s >= h {
            self.pending_s -= h;
            // Die bolt heaters: first order plus delay (thesis §4.2.1), exact per segment.
            self.bolts.advance(h);
            self.solve_die(self.bolts.mass_flow_at_gauge());
            self.march(false);
        }
    }

    /// Jump to the steady state for the current lagged heater outputs and inputs.
    pub(super) fn settle(&mut self) {
        self.solve_die(self.inputs.mass_flow);
        self.march(true);
    }

    fn solve_die(&mut self, mass_flow_multiplier: f64) {
        let reference = self.p.die.reference_pct;
        for (d, x) in self.zone_dev.iter_mut().zip(self.bolts.lagged()) {
            *d = x - reference;
        }
        self.kg_gr.apply(&self.zone_dev, &mut self.delta_f);
        let mass_in = self.p.mass_flow_kg_s * mass_flow_multiplier;
        self.inlet_pa = self.die.solve(mass_in, &self.delta_f, &mut self.lip_mass);
    }
}

fn nominal_speed(p: &FpParams, group: SpeedGroup) -> f64 {
    match group {
        SpeedGroup::Slow => p.slow_speed_m_s,
        SpeedGroup::Fast => p.fast_speed_m_s,
    }
}

fn roll_c(p: &FpParams, name: &str) -> f64 {
    p.units
        .iter()
        .find(|u| u.name == name)
        .and_then(|u| u.roll)
        .map_or(0.0, |r| r.water_c)
}

/// Lane widths on the casting drum (Eq. 3.37's neck-in η: edge lanes narrower), and the
/// forward-draw neck-in applied for the later units' entry widths.
fn cast_lane_widths(p: &FpParams) -> Vec<f64> {
    let lanes = p.lanes;
    let raw: Vec<f64> = (0..lanes)
        .map(|j| 1.0 - p.cast_edge_neck_in * edge_shape(j, lanes))
        .collect();
    let total: f64 = raw.iter().sum();
    raw.iter().map(|r| r / total * p.cast_width_m).collect()
}

/// How far the neck-in reaches into the trimmed sheet: e-folding distance / width.
const NECK_IN_REACH: f64 = 0.02;

/// 1 at the sheet edges, decaying into the sheet with an e-folding of 2 % of the width.
pub(super) fn edge_shape(j: usize, lanes: usize) -> f64 {
    edge_shape_with(j, lanes, NECK_IN_REACH)
}

/// 1 at the sheet edges, decaying into the sheet with an e-folding of `reach` × the width.
pub(super) fn edge_shape_with(j: usize, lanes: usize, reach: f64) -> f64 {
    let x = (j as f64 + 0.5) / lanes as f64;
    (-x.min(1.0 - x) / reach.max(1e-6)).exp()
}
