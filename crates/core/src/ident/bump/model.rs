//! From the fits of several bump groups to the model file the runtime loads
//! ([`crate::model::control_file::ControlModelFile`]).
//!
//! * Gain kp and σ² (Eq. 4.2): the mean over the groups (each group's zones share one shape).
//! * Delay d: the value most groups agree on (it is an integer; a mean would be meaningless),
//!   α: the mean over the groups that found that delay.
//! * Alignment: [`Alignment::fit`] over every measured centre; its straight line gives the
//!   controllers' `lanes_per_zone` / `centre_offset` (the convention of
//!   `SpatialResponse::centre_lane`: centre(n) = c·(n + 1) + offset − 1), and the bent map gives
//!   the lane map's `zone_centre_lanes` for every zone.

use thiserror::Error;

use super::{Alignment, AlignmentError, BumpFit, ZoneBump};
use crate::model::control_file::{
    BumpGroupMeta, ControlModelFile, ControlSection, IdentSection, LaneMapSection, ModelSection,
};
use crate::response::shape::Shape;

/// One group's experiment and fit.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupResult {
    pub bumps: Vec<ZoneBump>,
    /// The Gaussian fit (the shape the controllers use).
    pub fit: BumpFit,
    /// The four-parameter fit of the same data, if asked for.
    pub industrial: Option<Shape>,
}

/// Size of the line and of the experiment, for the file's `[ident]` section.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BumpDesign {
    pub zones: usize,
    pub lanes: usize,
    pub baseline_traverses: usize,
    pub response_traverses: usize,
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum BumpModelError {
    #[error("no bump group was evaluated")]
    NoGroups,
    #[error("group {group}: the controllers need a Gaussian fit (Eq. 4.2), got {shape:?}")]
    NotGaussian { group: usize, shape: Shape },
    #[error("the fitted gain {gain} is not positive: more heater must give thicker film (Eq. 5.1)")]
    Gain { gain: f64 },
    #[error(
        "the fitted delay is 0 traverses: the traverse that triggered a step cannot show it; \
         check that the experiment's traverse timing is right"
    )]
    ZeroDelay,
    #[error(transparent)]
    Alignment(#[from] AlignmentError),
    #[error(
        "the fitted zone → lane map is not increasing at zone {zone} ({lane} after {previous}): \
         bump with a larger step or over more traverses"
    )]
    NotIncreasing {
        zone: usize,
        lane: f64,
        previous: f64,
    },
    #[error("a fitted value is not finite")]
    NonFinite,
}

/// Combines the groups into a model file.
pub fn control_model_file(
    groups: &[GroupResult],
    design: BumpDesign,
) -> Result<ControlModelFile, BumpModelError> {
    if groups.is_empty() {
        return Err(BumpModelError::NoGroups);
    }
    let mut metas = Vec::with_capacity(groups.len());
    let (mut gain, mut sigma2) = (0.0, 0.0);
    for (group, g) in groups.iter().enumerate() {
        let Shape::Gaussian { gain: k, sigma2: s } = g.fit.shape else {
            return Err(BumpModelError::NotGaussian {
                group,
                shape: g.fit.shape,
            });
        };
        gain += k;
        sigma2 += s;
        metas.push(BumpGroupMeta {
            zones: g.bumps.iter().map(|b| b.zone).collect(),
            step_pct: g.bumps.first().map_or(0.0, |b| b.step),
            gain: k,
            sigma2: s,
            alpha: g.fit.dynamics.alpha,
            delay: g.fit.dynamics.delay,
            residual_rms_pct: g.fit.residual_rms,
        });
    }
    let n = groups.len() as f64;
    let (gain, sigma2) = (gain / n, sigma2 / n);
    if !(gain.is_finite() && sigma2.is_finite()) {
        return Err(BumpModelError::NonFinite);
    }
    if gain <= 0.0 {
        return Err(BumpModelError::Gain { gain });
    }

    let delay = most_common_delay(groups);
    if delay == 0 {
        return Err(BumpModelError::ZeroDelay);
    }
    let agreeing: Vec<f64> = groups
        .iter()
        .filter(|g| g.fit.dynamics.delay == delay)
        .map(|g| g.fit.dynamics.alpha)
        .collect();
    let alpha = agreeing.iter().sum::<f64>() / agreeing.len() as f64;

    let measured: Vec<(usize, f64)> = groups
        .iter()
        .flat_map(|g| g.fit.centres.iter().copied())
        .collect();
    let align = Alignment::fit(&measured)?;
    let top = design.lanes as f64 - 1.0;
    let mut centres = Vec::with_capacity(design.zones);
    for zone in 0..design.zones {
        let lane = align.lane_of(zone).clamp(0.0, top);
        if let Some(&previous) = centres.last()
            && lane <= previous
        {
            return Err(BumpModelError::NotIncreasing {
                zone,
                lane,
                previous,
            });
        }
        centres.push(lane);
    }
    let model = ModelSection {
        kp: gain,
        sigma2,
        lanes_per_zone: align.pitch,
        centre_offset: align.offset - align.pitch + 1.0,
        alpha,
        delay: delay as i64,
    };
    let industrial_shape = groups
        .iter()
        .filter_map(|g| g.industrial.map(|s| (g.fit.residual_rms, s)))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|p| p.1);
    Ok(ControlModelFile {
        control: ControlSection { model },
        lanemap: Some(LaneMapSection {
            zone_centre_lanes: centres,
        }),
        ident: Some(IdentSection {
            method: "bump".into(),
            zones: design.zones,
            lanes: design.lanes,
            baseline_traverses: design.baseline_traverses,
            response_traverses: design.response_traverses,
            shape: Shape::Gaussian { gain, sigma2 },
            industrial_shape,
            measured_centres: measured,
            groups: metas,
        }),
    })
}

/// The delay found by most groups; a tie goes to the smaller delay.
fn most_common_delay(groups: &[GroupResult]) -> usize {
    let mut delays: Vec<usize> = groups.iter().map(|g| g.fit.dynamics.delay).collect();
    delays.sort_unstable();
    let mut best = (0usize, 0usize);
    for run in delays.chunk_by(|a, b| a == b) {
        if run.len() > best.1 {
            best = (run[0], run.len());
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::response::FirstOrderDelay;

    fn group(zones: &[usize], gain: f64, sigma2: f64, delay: usize, alpha: f64) -> GroupResult {
        GroupResult {
            bumps: zones
                .iter()
                .map(|&zone| ZoneBump {
                    zone,
                    step: 10.0,
                    nominal_centre: 5.0 * zone as f64 + 2.0,
                })
                .collect(),
            fit: BumpFit {
                shape: Shape::Gaussian { gain, sigma2 },
                // A bowed map: the edge zones sit half a lane inwards.
                centres: zones
                    .iter()
                    .map(|&z| {
                        let bow = if z == 0 {
                            0.5
                        } else if z == 9 {
                            -0.5
                        } else {
                            0.0
                        };
                        (z, 5.0 * z as f64 + 2.0 + bow)
                    })
                    .collect(),
                dynamics: FirstOrderDelay { alpha, delay },
                steady_profile: vec![],
                residual_rms: 0.01,
            },
            industrial: None,
        }
    }

    const DESIGN: BumpDesign = BumpDesign {
        zones: 10,
        lanes: 50,
        baseline_traverses: 3,
        response_traverses: 12,
    };

    #[test]
    fn groups_combine_into_means_majority_delay_and_a_bent_map() {
        let groups = [
            group(&[0, 3, 6, 9], 0.14, 5.0, 3, 0.6),
            group(&[1, 4, 7], 0.16, 6.0, 3, 0.7),
            group(&[2, 5, 8], 0.15, 5.5, 4, 0.9),
        ];
        let f = control_model_file(&groups, DESIGN).unwrap();
        let m = f.control.model;
        assert!((m.kp - 0.15).abs() < 1e-12 && (m.sigma2 - 5.5).abs() < 1e-12);
        assert_eq!(m.delay, 3);
        assert!((m.alpha - 0.65).abs() < 1e-12, "α of the agreeing groups");
        let c = f.lanemap.unwrap().zone_centre_lanes;
        assert!(
            (c[0] - 2.5).abs() < 1e-9 && (c[9] - 46.5).abs() < 1e-9,
            "{c:?}"
        );
        assert!((c[5] - 27.0).abs() < 1e-9);
        // The line through the bowed centres, in the centre_lane convention.
        let line0 = m.lanes_per_zone + m.centre_offset - 1.0;
        assert!((m.lanes_per_zone - 5.0).abs() < 0.1 && (line0 - 2.0).abs() < 0.5);
    }

    #[test]
    fn non_physical_fits_are_refused() {
        assert_eq!(
            control_model_file(&[], DESIGN),
            Err(BumpModelError::NoGroups)
        );
        let g = [group(&[0, 5], 0.15, 5.5, 0, 0.5)];
        assert_eq!(
            control_model_file(&g, DESIGN),
            Err(BumpModelError::ZeroDelay)
        );
        let g = [group(&[0, 5], -0.15, 5.5, 2, 0.5)];
        assert!(matches!(
            control_model_file(&g, DESIGN),
            Err(BumpModelError::Gain { .. })
        ));
        let g = [group(&[4], 0.15, 5.5, 2, 0.5)];
        assert!(matches!(
            control_model_file(&g, DESIGN),
            Err(BumpModelError::Alignment(_))
        ));
    }
}
