//! Lane-mapper configuration: the raw serde form (`[lanemap]` table) and its validated form.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Largest spike-filter window: bounds the per-sample median work.
pub const MAX_SPIKE_WINDOW: usize = 31;

/// `[lanemap]` as written in a config file. Validate with [`LaneMapConfig::from_raw`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LaneMapConfigRaw {
    /// Measurement lanes M across the trimmed sheet.
    pub lanes: usize,
    /// Actuator zones N.
    pub zones: usize,
    /// Buffer size: samples kept per traverse (extra samples are dropped and counted).
    pub max_samples_per_traverse: usize,
    /// `"no_sheet_flag"` (gauge's own sheet detector) or `"thickness_drop"`.
    pub edge_detection: String,
    /// For `thickness_drop`: a sample is on the sheet when its value is at least this percentage
    /// of the traverse's median value.
    pub edge_threshold_pct: f64,
    /// Width cut from each detected edge, mm (set at most one of the two trims).
    pub edge_trim_mm: Option<f64>,
    /// Width cut from each detected edge, in lanes of the trimmed sheet.
    pub edge_trim_lanes: Option<f64>,
    /// Running-median window along the scan, samples (odd, 3..=31), 0 disables spike removal.
    pub spike_window: usize,
    /// A sample is a spike when it is more than this many robust σ (1.4826·MAD) from the median.
    pub spike_mad_k: f64,
    /// Longest run of empty lanes filled by interpolation; longer runs stay invalid.
    pub max_hole_lanes: usize,
    /// Exponential profile filter pole: filtered = α·previous + (1 − α)·new.
    pub filter_alpha: f64,
    /// Pole of the slower filter that learns the CD tilt apart from the MD trend.
    pub tilt_alpha: f64,
    /// σ of the Gaussian low-pass in time of the MD level along a traverse, s (module `md`);
    /// 0 removes only the traverse mean and the MD slope.
    pub md_filter_s: f64,
    /// Pole of the per-lane average that hands a repeated (CD) part of the MD estimate back to
    /// the CD profile.
    pub md_persist_alpha: f64,
    /// Linear lane→zone map: lanes outside the actuated width on the left.
    pub zone_left_offset_lanes: f64,
    /// Linear lane→zone map: lanes outside the actuated width on the right.
    pub zone_right_offset_lanes: f64,
    /// Non-linear map: per-zone centre lane (0-based, fractional, increasing); overrides linear.
    pub zone_centre_lanes: Option<Vec<f64>>,
    /// A traverse is invalid when more than this fraction of lanes is invalid.
    pub invalid_fraction_max: f64,
    /// Traverses in the rolling block for the MD/CD/residual variance partition.
    pub stats_block: usize,
}

impl Default for LaneMapConfigRaw {
    fn default() -> Self {
        Self {
            lanes: 245,
            zones: 49,
            max_samples_per_traverse: 8192,
            edge_detection: "no_sheet_flag".into(),
            edge_threshold_pct: 50.0,
            edge_trim_mm: None,
            edge_trim_lanes: Some(0.0),
            spike_window: 7,
            spike_mad_k: 5.0,
            max_hole_lanes: 3,
            filter_alpha: 0.0,
            tilt_alpha: 0.5,
            md_filter_s: 0.0,
            md_persist_alpha: 0.8,
            zone_left_offset_lanes: 0.0,
            zone_right_offset_lanes: 0.0,
            zone_centre_lanes: None,
            invalid_fraction_max: 0.2,
            stats_block: 10,
        }
    }
}

/// How the sheet edges are found in a traverse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EdgeDetection {
    /// The gauge's no-sheet flag.
    NoSheetFlag,
    /// Value below `threshold_pct` % of the traverse median.
    ThicknessDrop { threshold_pct: f64 },
}

/// Width removed at each detected edge before binning.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EdgeTrim {
    Mm(f64),
    Lanes(f64),
}

/// Lane→zone map.
#[derive(Debug, Clone, PartialEq)]
pub enum ZoneMap {
    /// Zones spread evenly between the offsets.
    Linear {
        left_offset_lanes: f64,
        right_offset_lanes: f64,
    },
    /// Per-zone centre lane, as found by identification.
    Table(Vec<f64>),
}

/// Validated lane-mapper configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneMapConfig {
    pub lanes: usize,
    pub zones: usize,
    pub max_samples_per_traverse: usize,
    pub edge_detection: EdgeDetection,
    pub edge_trim: EdgeTrim,
    /// 0 = off.
    pub spike_window: usize,
    pub spike_mad_k: f64,
    pub max_hole_lanes: usize,
    pub filter_alpha: f64,
    pub tilt_alpha: f64,
    pub md_filter_s: f64,
    pub md_persist_alpha: f64,
    pub zone_map: ZoneMap,
    pub invalid_fraction_max: f64,
    pub stats_block: usize,
}

/// A config value that failed validation; `key` is the full key path.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{key}: {reason}")]
pub struct LaneMapConfigError {
    pub key: String,
    pub reason: String,
}

fn bad(key: &str, reason: String) -> LaneMapConfigError {
    LaneMapConfigError {
        key: format!("lanemap.{key}"),
        reason,
    }
}

fn in_range(key: &str, v: f64, lo: f64, hi: f64, what: &str) -> Result<f64, LaneMapConfigError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(v)
    } else {
        Err(bad(key, format!("must be {what}, got {v}")))
    }
}

impl Default for LaneMapConfig {
    fn default() -> Self {
        match Self::from_raw(&LaneMapConfigRaw::default()) {
            Ok(c) => c,
            Err(e) => unreachable!("default lanemap config is invalid: {e}"),
        }
    }
}

impl LaneMapConfig {
    /// Checks every field of `raw`; the first failure names its key.
    pub fn from_raw(raw: &LaneMapConfigRaw) -> Result<Self, LaneMapConfigError> {
        if raw.lanes < 2 || raw.lanes > 100_000 {
            return Err(bad(
                "lanes",
                format!("must be in 2..=100000, got {}", raw.lanes),
            ));
        }
        if raw.zones < 1 || raw.zones > raw.lanes {
            return Err(bad(
                "zones",
                format!("must be in 1..=lanes ({}), got {}", raw.lanes, raw.zones),
            ));
        }
        if raw.max_samples_per_traverse < raw.lanes || raw.max_samples_per_traverse > 10_000_000 {
            return Err(bad(
                "max_samples_per_traverse",
                format!(
                    "must be in lanes..=10000000, got {}",
                    raw.max_samples_per_traverse
                ),
            ));
        }
        let edge_detection = match raw.edge_detection.as_str() {
            "no_sheet_flag" => EdgeDetection::NoSheetFlag,
            "thickness_drop" => EdgeDetection::ThicknessDrop {
                threshold_pct: in_range(
                    "edge_threshold_pct",
                    raw.edge_threshold_pct,
                    1.0,
                    99.0,
                    "a percentage in 1..=99",
                )?,
            },
            other => {
                return Err(bad(
                    "edge_detection",
                    format!("must be \"no_sheet_flag\" or \"thickness_drop\", got {other:?}"),
                ));
            }
        };
        let edge_trim = match (raw.edge_trim_mm, raw.edge_trim_lanes) {
            (Some(_), Some(_)) => {
                return Err(bad(
                    "edge_trim_mm",
                    "set edge_trim_mm or edge_trim_lanes, not both".into(),
                ));
            }
            (Some(mm), None) => {
                EdgeTrim::Mm(in_range("edge_trim_mm", mm, 0.0, 1e5, "a length ≥ 0")?)
            }
            (None, Some(l)) => EdgeTrim::Lanes(in_range(
                "edge_trim_lanes",
                l,
                0.0,
                raw.lanes as f64 / 4.0,
                "a count in 0..=lanes/4",
            )?),
            (None, None) => EdgeTrim::Mm(0.0),
        };
        let w = raw.spike_window;
        if w != 0 && (!(3..=MAX_SPIKE_WINDOW).contains(&w) || w.is_multiple_of(2)) {
            return Err(bad(
                "spike_window",
                format!("must be 0 or odd in 3..={MAX_SPIKE_WINDOW}, got {w}"),
            ));
        }
        let spike_mad_k = in_range(
            "spike_mad_k",
            raw.spike_mad_k,
            1.0,
            100.0,
            "a number in 1..=100",
        )?;
        if raw.max_hole_lanes > raw.lanes / 4 {
            return Err(bad(
                "max_hole_lanes",
                format!("must be at most lanes/4, got {}", raw.max_hole_lanes),
            ));
        }
        let filter_alpha = in_range(
            "filter_alpha",
            raw.filter_alpha,
            0.0,
            0.99,
            "a number in 0..=0.99",
        )?;
        let tilt_alpha = in_range(
            "tilt_alpha",
            raw.tilt_alpha,
            0.0,
            0.99,
            "a number in 0..=0.99",
        )?;
        let md_filter_s = in_range(
            "md_filter_s",
            raw.md_filter_s,
            0.0,
            60.0,
            "a time in 0..=60 s (0 = off)",
        )?;
        let md_persist_alpha = in_range(
            "md_persist_alpha",
            raw.md_persist_alpha,
            0.0,
            0.999,
            "a number in 0..=0.999",
        )?;
        let m = raw.lanes as f64;
        let zone_map = match &raw.zone_centre_lanes {
            Some(c) => {
                if c.len() != raw.zones {
                    return Err(bad(
                        "zone_centre_lanes",
                        format!("must have zones ({}) entries, got {}", raw.zones, c.len()),
                    ));
                }
                for (i, &x) in c.iter().enumerate() {
                    if !(x.is_finite() && x >= 0.0 && x <= m - 1.0) {
                        return Err(bad(
                            &format!("zone_centre_lanes[{i}]"),
                            format!("must be a lane in 0..={}, got {x}", m - 1.0),
                        ));
                    }
                    if i > 0 && x <= c[i - 1] {
                        return Err(bad(
                            &format!("zone_centre_lanes[{i}]"),
                            format!("must increase, got {x} after {}", c[i - 1]),
                        ));
                    }
                }
                ZoneMap::Table(c.clone())
            }
            None => {
                let l = in_range(
                    "zone_left_offset_lanes",
                    raw.zone_left_offset_lanes,
                    0.0,
                    m,
                    "a count in 0..=lanes",
                )?;
                let r = in_range(
                    "zone_right_offset_lanes",
                    raw.zone_right_offset_lanes,
                    0.0,
                    m,
                    "a count in 0..=lanes",
                )?;
                if m - l - r < raw.zones as f64 {
                    return Err(bad(
                        "zone_right_offset_lanes",
                        format!("offsets leave {} lanes for {} zones", m - l - r, raw.zones),
                    ));
                }
                ZoneMap::Linear {
                    left_offset_lanes: l,
                    right_offset_lanes: r,
                }
            }
        };
        let invalid_fraction_max = in_range(
            "invalid_fraction_max",
            raw.invalid_fraction_max,
            0.0,
            1.0,
            "a fraction in 0..=1",
        )?;
        if raw.stats_block < 2 || raw.stats_block > 1000 {
            return Err(bad(
                "stats_block",
                format!("must be in 2..=1000, got {}", raw.stats_block),
            ));
        }
        Ok(Self {
            lanes: raw.lanes,
            zones: raw.zones,
            max_samples_per_traverse: raw.max_samples_per_traverse,
            edge_detection,
            edge_trim,
            spike_window: w,
            spike_mad_k,
            max_hole_lanes: raw.max_hole_lanes,
            filter_alpha,
            tilt_alpha,
            md_filter_s,
            md_persist_alpha,
            zone_map,
            invalid_fraction_max,
            stats_block: raw.stats_block,
        })
    }
}
