//! `[line.fp]` validation: the first-principles model (thesis ch. 3–4), a preset with overrides.

use super::checks::{count, non_negative, positive};
use super::raw::{RawFp, RawLine};
use super::{KeyReason, LineConfig, LineModelConfig};
use crate::line::fp::FpParams;
use crate::line::fp::params::Deformation;

pub(super) fn validate_fp(l: &RawLine, fp: &RawFp) -> Result<LineConfig, KeyReason> {
    let zones = count("line.zones", l.zones.unwrap_or(10), 1, 4096)?;
    let lanes = count(
        "line.lanes",
        l.lanes.unwrap_or(zones as i64),
        zones.max(2),
        65536,
    )?;
    let mut p = match fp.preset.as_str() {
        "sc1" => FpParams::sc1(zones, lanes),
        "sc2" => FpParams::sc2(zones, lanes),
        other => {
            return Err((
                "line.fp.preset".into(),
                format!("must be \"sc1\" or \"sc2\", got {other:?}"),
            ));
        }
    };
    let lip_error_pct = non_negative("line.fp.lip_error_pct", fp.lip_error_pct.unwrap_or(1.5))?;
    p.md_step_s = positive("line.fp.md_step_s", fp.md_step_s.unwrap_or(p.md_step_s))?;
    p.mass_flow_kg_s = positive(
        "line.fp.mass_flow_kg_s",
        fp.mass_flow_kg_s.unwrap_or(p.mass_flow_kg_s),
    )?;
    p.slow_speed_m_s = positive(
        "line.fp.casting_speed_m_s",
        fp.casting_speed_m_s.unwrap_or(p.slow_speed_m_s),
    )?;
    p.fast_speed_m_s = positive(
        "line.fp.fast_nip_speed_m_s",
        fp.fast_nip_speed_m_s.unwrap_or(p.fast_speed_m_s),
    )?;
    if p.fast_speed_m_s < p.slow_speed_m_s {
        return Err((
            "line.fp.fast_nip_speed_m_s".into(),
            "must be at least the casting speed (forward draw)".into(),
        ));
    }
    let ratio = positive(
        "line.fp.sideways_draw_ratio",
        fp.sideways_draw_ratio.unwrap_or(p.sideways_draw_ratio),
    )?;
    if ratio < 1.0 {
        return Err((
            "line.fp.sideways_draw_ratio".into(),
            format!("must be >= 1, got {ratio}"),
        ));
    }
    p.sideways_draw_ratio = ratio;
    p.melt_c = positive("line.fp.melt_c", fp.melt_c.unwrap_or(p.melt_c))?;
    p.die.time_constant_s = non_negative(
        "line.fp.die_time_constant_s",
        fp.die_time_constant_s.unwrap_or(p.die.time_constant_s),
    )?;
    p.die.delay_s = non_negative(
        "line.fp.die_delay_s",
        fp.die_delay_s.unwrap_or(p.die.delay_s),
    )?;
    let edge = fp
        .draw_edge_neck_in
        .map(|v| non_negative("line.fp.draw_edge_neck_in", v))
        .transpose()?;
    if let Some(e) = edge {
        if e >= 0.9 {
            return Err((
                "line.fp.draw_edge_neck_in".into(),
                format!("must be below 0.9 (an edge lane narrower by that fraction), got {e}"),
            ));
        }
        for u in p.units.iter_mut() {
            if let Deformation::ForwardDraw { edge_extra, .. } = &mut u.deformation {
                *edge_extra = e;
            }
        }
    }
    let reach = positive(
        "line.fp.draw_neck_in_reach",
        fp.draw_neck_in_reach.unwrap_or(p.draw_neck_in_reach),
    )?;
    if reach > 0.25 {
        return Err((
            "line.fp.draw_neck_in_reach".into(),
            format!("must be at most 0.25 of the width, got {reach}"),
        ));
    }
    p.draw_neck_in_reach = reach;
    // The film leaves the line at the fast-nip / stenter speed of the preset.
    let line_speed_m_s = positive(
        "line.line_speed_m_s",
        l.line_speed_m_s.unwrap_or(p.fast_speed_m_s),
    )?;
    let seed = l.seed.unwrap_or(1);
    Ok(LineConfig {
        model: LineModelConfig::FirstPrinciples {
            params: p,
            lip_error_pct,
            seed,
        },
        line_speed_m_s,
    })
}
