//! `[line]` validation; the die response model's keys (thesis Eq. 4.1–4.4) are checked here and
//! `model = "first-principles"` is handed to [`super::first_principles`].

use filmcd_core::response::SpatialResponse;

use super::checks::{count, finite, non_negative, positive};
use super::first_principles::validate_fp;
use super::raw::RawLine;
use super::{KeyReason, LineConfig, LineModelConfig};
use crate::line::DieResponseParams;
use crate::line::disturbance::{CdDisturbanceParams, MdVariationParams};

pub(super) fn validate_line(l: &RawLine) -> Result<LineConfig, KeyReason> {
    let d = DieResponseParams::thesis_49();
    let line_speed_m_s = positive("line.line_speed_m_s", l.line_speed_m_s.unwrap_or(2.5))?;
    match (l.model.as_str(), &l.fp) {
        ("die-response", None) => {}
        ("first-principles", Some(fp)) => return validate_fp(l, fp),
        ("first-principles", None) => {
            return Err((
                "line.fp".into(),
                "required for model \"first-principles\"".into(),
            ));
        }
        ("die-response", Some(_)) => {
            return Err((
                "line.fp".into(),
                "only used by model \"first-principles\"".into(),
            ));
        }
        (other, _) => {
            return Err((
                "line.model".into(),
                format!("must be \"die-response\" or \"first-principles\", got {other:?}"),
            ));
        }
    }
    let zones = count(
        "line.zones",
        l.zones.unwrap_or(d.spatial.zones as i64),
        1,
        4096,
    )?;
    let lanes = count(
        "line.lanes",
        l.lanes.unwrap_or(d.spatial.lanes as i64),
        zones,
        65536,
    )?;
    let lanes_per_zone = positive(
        "line.lanes_per_zone",
        l.lanes_per_zone.unwrap_or(lanes as f64 / zones as f64),
    )?;
    let centre_offset = finite(
        "line.centre_offset",
        l.centre_offset.unwrap_or(-(lanes_per_zone - 1.0) / 2.0),
    )?;
    let sigma2 = positive("line.sigma2", l.sigma2.unwrap_or(d.spatial.sigma2))?;
    let kp = finite("line.kp", l.kp.unwrap_or(d.kp))?;
    let time_constant_s = non_negative(
        "line.time_constant_s",
        l.time_constant_s.unwrap_or(d.time_constant_s),
    )?;
    let delay_s = non_negative("line.delay_s", l.delay_s.unwrap_or(d.delay_s))?;
    if delay_s > 3600.0 {
        return Err((
            "line.delay_s".into(),
            format!("must be at most 3600 s, got {delay_s}"),
        ));
    }
    let reference_pct = finite(
        "line.reference_pct",
        l.reference_pct.unwrap_or(d.reference_pct),
    )?;
    if !(0.0..=100.0).contains(&reference_pct) {
        return Err((
            "line.reference_pct".into(),
            format!("must be a percentage in 0..=100, got {reference_pct}"),
        ));
    }
    let mean_thickness_um = positive(
        "line.mean_thickness_um",
        l.mean_thickness_um.unwrap_or(d.mean_thickness_um),
    )?;
    let width_mm = positive("line.width_mm", l.width_mm.unwrap_or(d.width_mm))?;
    let r = &l.disturbance;
    let cd = CdDisturbanceParams {
        amplitude_pct: non_negative(
            "line.disturbance.cd_amplitude_pct",
            r.cd_amplitude_pct.unwrap_or(d.cd.amplitude_pct),
        )?,
        modes: count(
            "line.disturbance.cd_modes",
            r.cd_modes.unwrap_or(d.cd.modes as i64),
            0,
            1000,
        )?,
        edge_pct: finite(
            "line.disturbance.edge_pct",
            r.edge_pct.unwrap_or(d.cd.edge_pct),
        )?,
        edge_width_mm: non_negative(
            "line.disturbance.edge_width_mm",
            r.edge_width_mm.unwrap_or(d.cd.edge_width_mm),
        )?,
    };
    let md = MdVariationParams {
        amplitude_pct: non_negative(
            "line.disturbance.md_amplitude_pct",
            r.md_amplitude_pct.unwrap_or(d.md.amplitude_pct),
        )?,
        period_s: positive(
            "line.disturbance.md_period_s",
            r.md_period_s.unwrap_or(d.md.period_s),
        )?,
    };
    if md.amplitude_pct >= 50.0 {
        return Err((
            "line.disturbance.md_amplitude_pct".into(),
            format!("must be below 50 %, got {}", md.amplitude_pct),
        ));
    }
    let spatial = SpatialResponse {
        zones,
        lanes,
        lanes_per_zone,
        sigma2,
        centre_offset,
    };
    let neck_in_lanes = finite("line.neck_in_lanes", l.neck_in_lanes.unwrap_or(0.0))?;
    // Centres stay in order while the map lane ↦ lane − neck_in·ξ³ is increasing: its slope
    // 1 − 3·neck_in·ξ²/half-width must stay positive.
    let half = (lanes as f64 - 1.0) / 2.0;
    if 3.0 * neck_in_lanes.abs() >= half.max(1.0) {
        return Err((
            "line.neck_in_lanes".into(),
            format!(
                "must be smaller than a third of the half-width ({:.2} lanes) so zone centres stay in order, got {neck_in_lanes}",
                half.max(1.0) / 3.0
            ),
        ));
    }
    let params = DieResponseParams {
        spatial,
        neck_in_lanes,
        kp,
        time_constant_s,
        delay_s,
        reference_pct,
        mean_thickness_um,
        width_mm,
        cd,
        md,
        seed: l.seed.unwrap_or(d.seed),
    };
    Ok(LineConfig {
        model: LineModelConfig::DieResponse(params),
        line_speed_m_s,
    })
}

#[cfg(test)]
mod tests {
    use crate::config::{ConfigError, LineModelConfig, PlantConfig};

    fn parse(neck_in: &str) -> Result<PlantConfig, ConfigError> {
        let text = format!(
            "[line]\nmodel = \"die-response\"\nzones = 20\nlanes = 100\nneck_in_lanes = {neck_in}\n"
        );
        PlantConfig::parse(&text, "plant.toml")
    }

    #[test]
    fn neck_in_key_is_read_and_range_checked() {
        let cfg = parse("3.0").unwrap();
        let LineModelConfig::DieResponse(p) = cfg.line.model else {
            panic!("die-response expected")
        };
        assert_eq!(p.neck_in_lanes, 3.0);
        // (lanes − 1)/2 = 49.5 lanes: the limit is 16.5, beyond it centres would cross.
        for bad in ["16.5", "-20.0", "nan", "inf"] {
            match parse(bad) {
                Err(ConfigError::Invalid { key, .. }) => assert_eq!(key, "line.neck_in_lanes"),
                other => panic!("{bad}: {other:?}"),
            }
        }
    }
}
