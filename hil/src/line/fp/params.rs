//! Parameters of the first-principles line (thesis ch. 3, Appendix A). The thesis keeps DTF's
//! values confidential, so these are physically plausible values for a PET line, each with its
//! source; presets SC1 (≈ 79 µm) and SC2 (≈ 250 µm) follow thesis Table 4.2's structure.

/// Roll contact on one face: series resistances of Eq. 3.26 (polymer half-thickness term is
/// added per cell from the local thickness).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RollContact {
    /// Water (or heating fluid) temperature inside the roll, °C.
    pub water_c: f64,
    /// Roll surface → polymer contact coefficient h_irp, W/m²K.
    pub h_irp: f64,
    /// Water → roll inner surface coefficient h_iwr, W/m²K.
    pub h_iwr: f64,
    /// Roll shell conductance k_r/d_r, W/m²K.
    pub k_r_over_d_r: f64,
}

/// Air on the film faces not touching a roll (Eq. 3.23, 3.25).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirSide {
    /// Surrounding air temperature T_s, °C.
    pub air_c: f64,
    /// Air → film surface coefficient h_isp, W/m²K.
    pub h_isp: f64,
    /// Include radiation εσ(T_s⁴ − T_p⁴) (thesis: not in the stenter, where air jets dominate).
    pub radiation: bool,
    /// Number of faces exposed (1 on a roll, 2 in a free span or the stenter).
    pub faces: f64,
}

/// Which line speed a unit runs at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpeedGroup {
    /// Casting drum, pre-heat rolls and slow-nip rolls (thesis: casting speed = slow-nip speed).
    Slow,
    /// Fast-nip rolls, cooling rolls, coaters and stenter (thesis: fast-nip speed = stenter speed).
    Fast,
}

/// What happens to the sheet at the exit of a unit (deformation modules).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Deformation {
    None,
    /// Forward draw (Eq. 3.40–3.44) into the next, faster unit; neck-in narrows the sheet by
    /// `width_ratio` overall, `edge_extra` more at the edges.
    ForwardDraw {
        width_ratio: f64,
        edge_extra: f64,
    },
    /// Sideways draw (Eq. 3.45–3.56) to Λ × the entry width.
    SidewaysDraw,
    /// Toe-in: the stenter rails converge by this fraction of the width (crystallisation).
    ToeIn(f64),
}

/// One unit operation on the MD mesh (mass and heat transfer modules, Eq. 3.10, 3.29).
#[derive(Debug, Clone, PartialEq)]
pub struct UnitParams {
    pub name: &'static str,
    /// Film path length through the unit, m.
    pub length_m: f64,
    pub speed: SpeedGroup,
    pub roll: Option<RollContact>,
    pub air: AirSide,
    /// Mass fraction crystalline M_c (Eq. 3.13).
    pub crystallinity: f64,
    pub deformation: Deformation,
}

/// Stress–strain law of Eq. 3.51–3.53: σ = C1(1 − e^(−C2 ε)) + C3 ε³ (bar), C_k = α_k − β_k T + χ_k R.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StressStrain {
    pub alpha: [f64; 3],
    pub beta: [f64; 3],
    pub chi: [f64; 3],
}

/// Die geometry and melt (Eq. 3.30–3.36). Rows 2–4 are taper, land, die-bolt row; row 5 the lip.
#[derive(Debug, Clone, PartialEq)]
pub struct DieParams {
    /// Melt viscosity μ, Pa·s.
    pub viscosity_pa_s: f64,
    /// Melt density ρ, kg/m³.
    pub melt_density: f64,
    /// Die-lip width, m.
    pub width_m: f64,
    /// Manifold (body row) half-width H and depth, m (Eq. 3.30–3.31).
    pub manifold_half_width_m: f64,
    pub manifold_depth_m: f64,
    /// (length L, gap g) of the taper, land and die-bolt rows, m (Eq. 3.32).
    pub rows: [(f64, f64); 3],
    /// Time constant and delay of the die bolt heaters' effect on flow, s.
    pub time_constant_s: f64,
    pub delay_s: f64,
    /// Heater output at which the lip flow is uniform (ξ is fitted there, Eq. 4.5), %.
    pub reference_pct: f64,
    /// Spatial response σ² in lanes² at the lip (Eq. 4.2).
    pub sigma2: f64,
    /// Target final-profile response at the zone centre per % heater output (kp; kg is tuned to it).
    pub kp: f64,
}

/// Everything the first-principles line needs.
#[derive(Debug, Clone, PartialEq)]
pub struct FpParams {
    pub zones: usize,
    pub lanes: usize,
    pub die: DieParams,
    /// Mass flow into the die, kg/s.
    pub mass_flow_kg_s: f64,
    /// Melt temperature leaving the die, °C.
    pub melt_c: f64,
    pub slow_speed_m_s: f64,
    pub fast_speed_m_s: f64,
    /// Sideways-draw ratio Λ (exit width / entry width).
    pub sideways_draw_ratio: f64,
    /// Cast sheet width on the drum, m; casting neck-in: edge lanes narrower by this fraction.
    pub cast_width_m: f64,
    pub cast_edge_neck_in: f64,
    /// How far the forward draw's neck-in reaches into the sheet: e-folding distance / width.
    /// Its depth (the `ForwardDraw` unit's `edge_extra`, `width_ratio`) is the preset draw
    /// ratio's and follows the draw (`setup::neck_in_scale`).
    pub draw_neck_in_reach: f64,
    pub units: Vec<UnitParams>,
    pub stress_strain: StressStrain,
    /// Solid film density ρ (thickness = W/ρ), kg/m³.
    pub film_density: f64,
    /// Polymer conductivity k_p, W/mK.
    pub conductivity: f64,
    /// Glass transition T_g, °C: C_p = 1300 J/kgK at and below it (thesis §3.3.2).
    pub glass_c: f64,
    /// MD time step of the mesh, s (cells are v·step long; transport is exact at nominal speed).
    pub md_step_s: f64,
}

const fn air(air_c: f64, h_isp: f64, radiation: bool, faces: f64) -> AirSide {
    AirSide {
        air_c,
        h_isp,
        radiation,
        faces,
    }
}

impl FpParams {
    /// SC1-like: 79 µm PET film, 49 zones on `lanes` lanes.
    pub fn sc1(zones: usize, lanes: usize) -> Self {
        Self::pet_line(zones, lanes, 0.80, 0.45, 1.50)
    }

    /// SC2-like: 250 µm PET film (same mass flow, slower line).
    pub fn sc2(zones: usize, lanes: usize) -> Self {
        Self::pet_line(zones, lanes, 0.80, 0.142, 0.474)
    }

    fn pet_line(zones: usize, lanes: usize, mass_flow: f64, slow: f64, fast: f64) -> Self {
        let roll = |water_c| RollContact {
            water_c,
            h_irp: 800.0,
            h_iwr: 3000.0,
            k_r_over_d_r: 5000.0,
        };
        let unit = |name, length_m, speed, roll, air, crystallinity, deformation| UnitParams {
            name,
            length_m,
            speed,
            roll,
            air,
            crystallinity,
            deformation,
        };
        use Deformation as D;
        use SpeedGroup::{Fast, Slow};
        Self {
            zones,
            lanes,
            die: DieParams {
                viscosity_pa_s: 200.0,
                melt_density: 1200.0,
                width_m: 1.45,
                manifold_half_width_m: 0.02,
                manifold_depth_m: 0.04,
                rows: [(0.08, 8.0e-3), (0.04, 5.0e-3), (0.010, 2.5e-3)],
                time_constant_s: 60.0,
                delay_s: 5.0,
                reference_pct: 50.0,
                // Eq. 4.2's 5.5 lanes² at 5 lanes per zone, kept physically the same width.
                sigma2: 5.5 * (lanes as f64 / zones as f64 / 5.0).powi(2),
                kp: 0.15,
            },
            mass_flow_kg_s: mass_flow,
            melt_c: 285.0,
            slow_speed_m_s: slow,
            fast_speed_m_s: fast,
            sideways_draw_ratio: 3.6,
            cast_width_m: 1.40,
            // Neck-in left on the trimmed sheet: edge lanes 1 % narrower on the drum and 1 %
            // more in the forward draw, within ≈ 2 % of the width of each edge (`edge_shape`;
            // the thick edge beads themselves are held by the stenter clips and trimmed).
            cast_edge_neck_in: 0.01,
            draw_neck_in_reach: 0.02,
            // Heat transfer set so that Table 4.3's temperature signs come out (hil/tests/
            // fp_step_tests.rs): contact lengths, coefficients and air/water temperatures inside
            // the plausible ranges below; sources in runtime-config/plant-fp-sc1.toml.
            units: vec![
                // Pinned cast sheet on a chilled drum (~1.5 m diameter, 300° wrap): quenched
                // below T_g (≈ 73 °C mean at take-off).
                unit(
                    "cast",
                    4.0,
                    Slow,
                    Some(RollContact {
                        h_irp: 2400.0,
                        ..roll(15.0)
                    }),
                    air(25.0, 10.0, true, 1.0),
                    0.0,
                    D::None,
                ),
                // Heated MD pre-heat rolls (short wraps): the sheet reaches ≈ 82 °C, just above T_g, for the draw.
                unit(
                    "pre-heat",
                    2.0,
                    Slow,
                    Some(RollContact {
                        h_irp: 400.0,
                        ..roll(100.0)
                    }),
                    air(25.0, 10.0, true, 1.0),
                    0.0,
                    D::ForwardDraw {
                        width_ratio: 0.97,
                        edge_extra: 0.01,
                    },
                ),
                // The draw gap between slow and fast nips: a short free span in the room air.
                unit(
                    "forward-draw",
                    0.5,
                    Fast,
                    None,
                    air(30.0, 15.0, true, 2.0),
                    0.0,
                    D::None,
                ),
                // The fast-nip rolls that end the draw (thesis §3.6 models them as a roll unit):
                // tempered at 45 °C, so the drawn film starts cooling below T_g on them. The
                // drawn film's temperature (Table 4.3 "FD") is read where it leaves them.
                unit(
                    "fast-nip",
                    0.6,
                    Fast,
                    Some(RollContact {
                        h_irp: 800.0,
                        ..roll(45.0)
                    }),
                    air(25.0, 10.0, true, 1.0),
                    0.0,
                    D::None,
                ),
                // Chill rolls after the fast nip: below T_g again (≈ 60 °C).
                unit(
                    "cooling",
                    0.6,
                    Fast,
                    Some(RollContact {
                        h_irp: 1300.0,
                        ..roll(15.0)
                    }),
                    air(25.0, 10.0, true, 1.0),
                    0.0,
                    D::None,
                ),
                unit(
                    "coaters",
                    3.5,
                    Fast,
                    None,
                    air(30.0, 6.0, true, 2.0),
                    0.0,
                    D::None,
                ),
                // Stenter zones: impinging hot-air jets on both faces (Eq. 3.23 without radiation).
                // The film is drawn sideways as it enters the diverging rails (thesis §3.9.1
                // assumption 1: it stretches instantaneously), so the sideways-draw stage
                // heats the drawn film.
                unit(
                    "stenter pre-heat",
                    4.8,
                    Fast,
                    None,
                    air(140.0, 50.0, false, 2.0),
                    0.0,
                    D::SidewaysDraw,
                ),
                unit(
                    "sideways-draw",
                    3.7,
                    Fast,
                    None,
                    // Gentle air in the draw zone, held near the draw temperature (≈ 95 °C).
                    air(100.0, 20.0, false, 2.0),
                    0.0,
                    D::None,
                ),
                unit(
                    "crystallisation",
                    8.7,
                    Fast,
                    None,
                    air(220.0, 27.0, false, 2.0),
                    0.4,
                    D::ToeIn(0.02),
                ),
                unit(
                    "stenter cooling",
                    5.4,
                    Fast,
                    None,
                    air(45.0, 25.0, false, 2.0),
                    0.4,
                    D::None,
                ),
            ],
            stress_strain: StressStrain {
                alpha: [60.0, 3.0, 1.2],
                beta: [0.25, 0.008, 0.006],
                chi: [0.05, 0.0, 0.001],
            },
            film_density: 1390.0,
            conductivity: 0.2,
            glass_c: 80.0,
            md_step_s: 0.2,
        }
    }

    /// The units whose exits are the locations of thesis Table 4.3: Cast, PH, FD (the drawn
    /// film leaving the fast-nip rolls that end the draw), Cool, ST1 (stenter before the
    /// sideways draw), ST2 (the exit of the sideways-draw stage, i.e. the film just after the
    /// draw: thesis Fig. 4.3 splits the stenter into the stages prior to, the sideways draw
    /// itself and the stages posterior to it, and ST1–ST3 are read at their boundaries), ST3
    /// (stenter exit).
    pub const LOCATIONS: [&'static str; 7] = [
        "cast",
        "pre-heat",
        "fast-nip",
        "cooling",
        "stenter pre-heat",
        "sideways-draw",
        "stenter cooling",
    ];
}

/// Specific heat capacity C_p(T, M_c) of PET (Eq. 3.13–3.15), J/kgK: 1300 at and below T_g,
/// else linear amorphous and crystalline parts (approximate fits to ATHAS data-bank values for
/// PET; the thesis' κ, ψ are confidential).
#[inline(always)]
pub fn specific_heat(t_c: f64, crystallinity: f64, glass_c: f64) -> f64 {
    // A select, not an early return: the mesh's hot loop vectorises through it.
    let amorphous = 1300.0 + 2.6 * (t_c - glass_c);
    let crystalline = 1150.0 + 1.8 * (t_c - glass_c);
    let above = amorphous * (1.0 - crystallinity) + crystalline * crystallinity;
    if t_c <= glass_c { 1300.0 } else { above }
}

/// Infrared emissivity of a PET film of thickness `h_um` (Beer–Lambert absorption over the film;
/// thin films are partly transparent): 0.9·(1 − e^(−h/60 µm)).
pub fn emissivity(h_um: f64) -> f64 {
    0.9 * (1.0 - (-h_um / 60.0).exp())
}
