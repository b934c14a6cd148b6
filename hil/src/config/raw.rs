//! Stage one of the plant config: the file as written. Unknown keys are refused; every value
//! is optional where a default exists, and stage two (`validate*`) checks it.

use serde::Deserialize;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPlantConfig {
    pub(super) line: RawLine,
    #[serde(default)]
    pub(super) time: RawTime,
    #[serde(default)]
    pub(super) can: toml::Table,
    #[serde(default)]
    pub(super) gauge: toml::Table,
    #[serde(default)]
    pub(super) line_plc: crate::line_plc::LinePlcConfigRaw,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTime {
    pub(super) scale: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawLine {
    pub(super) model: String,
    pub(super) zones: Option<i64>,
    pub(super) lanes: Option<i64>,
    pub(super) lanes_per_zone: Option<f64>,
    pub(super) centre_offset: Option<f64>,
    pub(super) neck_in_lanes: Option<f64>,
    pub(super) kp: Option<f64>,
    pub(super) sigma2: Option<f64>,
    pub(super) time_constant_s: Option<f64>,
    pub(super) delay_s: Option<f64>,
    pub(super) reference_pct: Option<f64>,
    pub(super) mean_thickness_um: Option<f64>,
    pub(super) width_mm: Option<f64>,
    pub(super) line_speed_m_s: Option<f64>,
    pub(super) seed: Option<u64>,
    #[serde(default)]
    pub(super) disturbance: RawDisturbance,
    pub(super) fp: Option<RawFp>,
}

/// `[line.fp]`: the first-principles model (thesis ch. 3–4); every key overrides the preset.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawFp {
    pub(super) preset: String,
    pub(super) lip_error_pct: Option<f64>,
    pub(super) md_step_s: Option<f64>,
    pub(super) mass_flow_kg_s: Option<f64>,
    pub(super) casting_speed_m_s: Option<f64>,
    pub(super) fast_nip_speed_m_s: Option<f64>,
    pub(super) sideways_draw_ratio: Option<f64>,
    pub(super) melt_c: Option<f64>,
    pub(super) die_time_constant_s: Option<f64>,
    pub(super) die_delay_s: Option<f64>,
    pub(super) draw_edge_neck_in: Option<f64>,
    pub(super) draw_neck_in_reach: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawDisturbance {
    pub(super) cd_amplitude_pct: Option<f64>,
    pub(super) cd_modes: Option<i64>,
    pub(super) edge_pct: Option<f64>,
    pub(super) edge_width_mm: Option<f64>,
    pub(super) md_amplitude_pct: Option<f64>,
    pub(super) md_period_s: Option<f64>,
}
