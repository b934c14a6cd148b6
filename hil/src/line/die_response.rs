//! The die response line: thesis Eq. 4.1–4.4 made continuous in process time.
//!
//! y(t) = kp · Gr · (x(t) − u_ref), where x is the applied heater output passed through the
//! transport delay d and the first-order lag g of Eq. 5.2 (time constant τ, so over a traverse T
//! the thesis' pole is α = e^(−T/τ)). Gr = G − column means (Eq. 4.4) keeps the mean thickness
//! unchanged by actuator moves. u_ref is the setpoint at which the die (with its mass-flow
//! correction ξ, Eq. 4.5) lays a flat sheet; u_ref = 0 is the thesis' literal form.
//!
//! Thickness at the gauge: h = h̄ · m_flow(t − d) / v_speed(t) · md(t) · (1 + (y + d_cd)/100),
//! with d_cd the seeded zero-mean CD disturbance and md the MD variation.

use filmcd_core::response::{SpatialResponse, gaussian_g, mean_free};
use filmcd_core::truth::TrueResponse;

use super::bolts::DieBolts;
use super::disturbance::{CdDisturbanceParams, MdVariation, MdVariationParams, cd_disturbance_pct};
use super::{InputError, LineModel, SheetProfile, StepError, check_multiplier, check_step};

/// Validated parameters of the die response line (see `runtime-config/plant-die-response.toml`).
#[derive(Debug, Clone, PartialEq)]
pub struct DieResponseParams {
    /// Zones N, lanes M, lanes per zone c, σ² and zone centring (thesis Eq. 4.2).
    pub spatial: SpatialResponse,
    /// Neck-in of the zone centres, lanes: zone n acts at
    /// `centre_lane(n) − neck_in_lanes · ξ_n³`, ξ_n ∈ [−1, 1] its position across the lanes, so
    /// the edge zones are pulled inwards by up to this much and the middle barely moves (a
    /// non-linear zone → lane map, as film necking gives). 0 = the linear map of Eq. 4.2.
    pub neck_in_lanes: f64,
    /// Process gain kp: % thickness per % heater output at the zone centre (thesis: 0.15).
    pub kp: f64,
    /// Time constant τ of the first-order lag g, s.
    pub time_constant_s: f64,
    /// Die-to-gauge transport delay d, s.
    pub delay_s: f64,
    /// Heater output at which the sheet is flat, % (u_ref).
    pub reference_pct: f64,
    /// Mean thickness h̄ at nominal mass flow and speed, µm.
    pub mean_thickness_um: f64,
    /// Film width at the gauge, mm.
    pub width_mm: f64,
    pub cd: CdDisturbanceParams,
    pub md: MdVariationParams,
    /// Seed of the CD and MD disturbances.
    pub seed: u64,
}

impl DieResponseParams {
    /// Lane (0-based, fractional) at which zone `n` peaks, neck-in included.
    pub fn zone_centre_lane(&self, n: usize) -> f64 {
        let linear = self.spatial.centre_lane(n);
        let half = (self.spatial.lanes as f64 - 1.0) / 2.0;
        let xi = if half > 0.0 {
            ((linear - half) / half).clamp(-1.0, 1.0)
        } else {
            0.0
        };
        linear - self.neck_in_lanes * xi * xi * xi
    }

    /// kp·Gr (M × N, row-major): the Gaussian of Eq. 4.2 around each zone's (necked-in) centre,
    /// each column's mean removed (Eq. 4.4).
    pub fn kp_gr(&self) -> Vec<f64> {
        let s = &self.spatial;
        let gr = mean_free(gaussian_g(s.lanes, s.zones, s.sigma2, |n| {
            self.zone_centre_lane(n)
        }));
        // nalgebra is column-major; the line's row per lane wants row-major.
        gr.transpose().iter().map(|g| self.kp * g).collect()
    }

    /// The thesis' real-life line (49 zones, 245 lanes, kp 0.15, σ² 5.5) with the shipped
    /// config's assumed timing and disturbances.
    pub fn thesis_49() -> Self {
        Self {
            spatial: SpatialResponse::thesis_49(),
            neck_in_lanes: 0.0,
            kp: 0.15,
            time_constant_s: 120.0,
            delay_s: 60.0,
            reference_pct: 50.0,
            mean_thickness_um: 79.0,
            width_mm: 4900.0,
            cd: CdDisturbanceParams {
                amplitude_pct: 1.0,
                modes: 8,
                edge_pct: 1.5,
                edge_width_mm: 100.0,
            },
            md: MdVariationParams {
                amplitude_pct: 0.3,
                period_s: 120.0,
            },
            seed: 1,
        }
    }
}

/// Die response line model; see the module docs for the equations.
#[derive(Debug, Clone)]
pub struct DieResponseLine {
    p: DieResponseParams,
    /// kp·Gr, row-major M × N.
    kp_gr: Vec<f64>,
    /// Stuck bolts, transport delay and heater lag.
    bolts: DieBolts,
    mass_flow: f64,
    speed: f64,
    cd_pct: Vec<f64>,
    /// CD disturbance steps of the scenario (`cd-step`), % per lane.
    cd_step_pct: Vec<f64>,
    md: MdVariation,
    /// Cached y + d_cd per lane, %, refreshed after every step.
    shape_pct: Vec<f64>,
    /// Cached lane profile without the MD factor, µm.
    profile_um: Vec<f64>,
    t_s: f64,
}

impl DieResponseLine {
    /// Build the line at rest: every zone has applied `reference_pct` for ever (flat die response).
    pub fn new(p: DieResponseParams) -> Self {
        let (zones, lanes) = (p.spatial.zones, p.spatial.lanes);
        let kp_gr = p.kp_gr();
        let bolts = DieBolts::new(zones, p.reference_pct, p.time_constant_s, p.delay_s);
        let cd_pct = cd_disturbance_pct(lanes, p.width_mm, &p.cd, p.seed);
        let md = MdVariation::new(&p.md, p.seed);
        let mut line = Self {
            kp_gr,
            bolts,
            mass_flow: 1.0,
            speed: 1.0,
            cd_pct,
            cd_step_pct: vec![0.0; lanes],
            md,
            shape_pct: vec![0.0; lanes],
            profile_um: vec![0.0; lanes],
            t_s: 0.0,
            p,
        };
        line.refresh_profile();
        line
    }

    pub fn params(&self) -> &DieResponseParams {
        &self.p
    }

    /// The die response part y (% of mean, per lane) alone, without the CD disturbance.
    pub fn die_response_pct(&self, out: &mut [f64]) {
        for (o, (s, d)) in out.iter_mut().zip(self.shape_pct.iter().zip(&self.cd_pct)) {
            *o = s - d;
        }
    }

    /// Mean thickness across the lanes at the gauge now, without the MD variation, µm.
    pub fn mean_thickness_um(&self) -> f64 {
        self.p.mean_thickness_um * self.bolts.mass_flow_at_gauge() / self.speed
    }

    fn refresh_profile(&mut self) {
        let zones = self.p.spatial.zones;
        let mean = self.mean_thickness_um();
        for (m, (shape, prof)) in self
            .shape_pct
            .iter_mut()
            .zip(self.profile_um.iter_mut())
            .enumerate()
        {
            let row = &self.kp_gr[m * zones..(m + 1) * zones];
            let y: f64 = row
                .iter()
                .zip(self.bolts.lagged())
                .map(|(g, x)| g * (x - self.p.reference_pct))
                .sum();
            *shape = y + self.cd_pct[m] + self.cd_step_pct[m];
            *prof = mean * (1.0 + *shape / 100.0);
        }
    }
}

impl SheetProfile for DieResponseLine {
    fn width_mm(&self) -> f64 {
        self.p.width_mm
    }

    fn thickness_um(&self, cd_mm: f64, t_s: f64) -> f64 {
        super::interpolate_lanes(&self.profile_um, self.p.width_mm, cd_mm) * self.md.factor(t_s)
    }
}

impl LineModel for DieResponseLine {
    fn zones(&self) -> usize {
        self.p.spatial.zones
    }

    fn lanes(&self) -> usize {
        self.p.spatial.lanes
    }

    fn time_s(&self) -> f64 {
        self.t_s
    }

    fn step(&mut self, dt_s: f64, applied_pct: &[f64]) -> Result<(), StepError> {
        let zones = self.p.spatial.zones;
        check_step(dt_s, applied_pct, zones)?;
        self.bolts.apply(applied_pct, self.mass_flow);
        self.bolts.advance(dt_s);
        self.t_s += dt_s;
        self.refresh_profile();
        Ok(())
    }

    fn true_lane_profile_um(&self, out: &mut [f64]) {
        let md = self.md.factor(self.t_s);
        for (o, p) in out.iter_mut().zip(&self.profile_um) {
            *o = p * md;
        }
    }

    fn true_disturbance_pct(&self) -> Vec<f64> {
        self.cd_pct.clone()
    }

    fn reference_pct(&self) -> f64 {
        self.p.reference_pct
    }

    fn true_response(&self) -> TrueResponse {
        let s = &self.p.spatial;
        TrueResponse::DieResponse {
            kp: self.p.kp,
            sigma2: s.sigma2,
            lanes_per_zone: s.lanes_per_zone,
            centre_offset: s.centre_offset,
            zone_centres: (0..s.zones).map(|n| self.p.zone_centre_lane(n)).collect(),
        }
    }

    fn set_disturbances(
        &mut self,
        mass_flow: f64,
        speed: f64,
        stuck_zones: &[usize],
    ) -> Result<(), InputError> {
        check_multiplier("mass flow", mass_flow)?;
        check_multiplier("fast-nip roll speed", speed)?;
        self.bolts.set_stuck(stuck_zones)?;
        self.mass_flow = mass_flow;
        // Speed acts at the fast-nip rolls, close enough to the gauge to take effect at once.
        self.speed = speed;
        self.refresh_profile();
        Ok(())
    }

    fn set_dead_elements(&mut self, dead_zones: &[usize]) -> Result<(), InputError> {
        self.bolts.set_dead(dead_zones)?;
        self.refresh_profile();
        Ok(())
    }

    fn set_cd_steps(&mut self, steps: &[(usize, f64)]) -> Result<(), InputError> {
        let zones = self.p.spatial.zones;
        if let Some(&(zone, _)) = steps.iter().find(|(z, _)| *z >= zones) {
            return Err(InputError::ZoneOutOfRange { zone, zones });
        }
        self.cd_step_pct.fill(0.0);
        for &(zone, amplitude) in steps {
            let column = |m: usize| self.kp_gr[m * zones + zone];
            let lanes = self.cd_step_pct.len();
            let peak = (0..lanes).map(column).fold(0.0, f64::max);
            if peak > 0.0 {
                for (m, v) in self.cd_step_pct.iter_mut().enumerate() {
                    *v += amplitude * self.kp_gr[m * zones + zone] / peak;
                }
            }
        }
        self.refresh_profile();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neck_in_pulls_edge_zones_inwards_and_zero_keeps_eq_4_2() {
        let p = DieResponseParams::thesis_49();
        let gr = p.spatial.gr();
        let kp_gr = p.kp_gr();
        let (zones, lanes) = (p.spatial.zones, p.spatial.lanes);
        for m in 0..lanes {
            for n in 0..zones {
                assert!((kp_gr[m * zones + n] - p.kp * gr[(m, n)]).abs() < 1e-12);
            }
        }
        let necked = DieResponseParams {
            neck_in_lanes: 3.0,
            ..p.clone()
        };
        let first = necked.zone_centre_lane(0) - p.zone_centre_lane(0);
        let last = necked.zone_centre_lane(zones - 1) - p.zone_centre_lane(zones - 1);
        let middle = necked.zone_centre_lane(zones / 2) - p.zone_centre_lane(zones / 2);
        assert!(first > 2.5 && first <= 3.0, "zone 0 moved {first}");
        assert!((-3.0..-2.5).contains(&last), "last zone moved {last}");
        assert!(middle.abs() < 1e-9, "middle zone moved {middle}");
        // Every column of kp·Gr stays mean-free (Eq. 4.4) and peaks at its necked-in centre.
        let k = necked.kp_gr();
        for n in 0..zones {
            let col: Vec<f64> = (0..lanes).map(|m| k[m * zones + n]).collect();
            assert!(col.iter().sum::<f64>().abs() < 1e-9);
            let peak = (0..lanes)
                .max_by(|&a, &b| col[a].total_cmp(&col[b]))
                .unwrap_or(0);
            assert!((peak as f64 - necked.zone_centre_lane(n)).abs() <= 0.5);
        }
    }
}
