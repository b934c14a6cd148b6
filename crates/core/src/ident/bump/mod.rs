//! Die response estimation from bump tests (thesis §4.2.1, Eq. 4.1–4.4): one zone, or an
//! interleaved group of zones far enough apart, is stepped by a known amount and the profile is
//! recorded every traverse.
//!
//! 1. Dynamics ([`dynamics`]): delay d (exact, by enumeration) and pole α from the projection of
//!    every post-bump profile on the late-time pattern.
//! 2. Steady-state pattern: per lane, least squares of the deviations on the fitted unit step
//!    response (uses every post-bump traverse, not just the last few).
//! 3. Shape and centres ([`shape`]): Levenberg–Marquardt on the mean-free sum of the bumped
//!    zones' shapes, with one shared shape and one centre per zone (the zone-to-lane alignment).
//!
//! [`Alignment`] then combines the centres of several experiments into a zone → lane map, and
//! [`control_model_file`] turns the groups' fits into the model file the runtime loads.

mod alignment;
pub mod dynamics;
mod lm;
pub mod model;
pub mod shape;

use crate::response::shape::{Shape, ShapeKind};
pub use alignment::{Alignment, AlignmentError};
pub use model::{BumpDesign, BumpModelError, GroupResult, control_model_file};
pub use shape::bumped_profile;

use nalgebra::DMatrix;
use thiserror::Error;

use crate::response::FirstOrderDelay;

/// One zone of a bump test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZoneBump {
    pub zone: usize,
    /// Set-point step in % (may be negative).
    pub step: f64,
    /// Where the zone is expected to act (lane, 0-based): the search starts here.
    pub nominal_centre: f64,
}

/// Recorded bump test.
#[derive(Debug, Clone, PartialEq)]
pub struct BumpExperiment {
    /// lanes × traverses, % deviation from the scan mean (Eq. 4.3).
    pub profiles: DMatrix<f64>,
    /// First traverse at which the stepped set-points were applied (≥ 1: traverses before it are
    /// the baseline).
    pub bump_start: usize,
    pub bumps: Vec<ZoneBump>,
}

/// Fit options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BumpSettings {
    pub shape: ShapeKind,
    /// Largest delay (traverses) tried.
    pub max_delay: usize,
    /// Half-width (lanes) of the window around each nominal centre searched for the peak.
    pub search_half_width: f64,
}

impl Default for BumpSettings {
    fn default() -> Self {
        Self {
            shape: ShapeKind::Gaussian,
            max_delay: 10,
            search_half_width: 5.0,
        }
    }
}

/// Result of a bump test.
#[derive(Debug, Clone, PartialEq)]
pub struct BumpFit {
    pub shape: Shape,
    /// (zone, centre lane) per bumped zone.
    pub centres: Vec<(usize, f64)>,
    pub dynamics: FirstOrderDelay,
    /// Per-lane steady-state response to the experiment's steps, in %.
    pub steady_profile: Vec<f64>,
    /// RMS of the shape fit residual over the lanes, in %.
    pub residual_rms: f64,
}

/// Why a bump test could not be evaluated.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum BumpError {
    #[error(
        "bump.bump_start: must leave at least 1 baseline and {min_after} response traverses, got {bump_start} of {traverses}"
    )]
    Traverses {
        bump_start: usize,
        traverses: usize,
        min_after: usize,
    },
    #[error("bump.bumps: at least one zone must be bumped")]
    NoBumps,
    #[error("bump.bumps[{index}]: step must be a non-zero finite number, got {step}")]
    Step { index: usize, step: f64 },
    #[error("bump.bumps[{index}].nominal_centre: must be within the {lanes} lanes, got {centre}")]
    Centre {
        index: usize,
        centre: f64,
        lanes: usize,
    },
    #[error("profile lane {lane} traverse {traverse} is not finite ({value})")]
    NonFinite {
        lane: usize,
        traverse: usize,
        value: f64,
    },
    #[error("the profiles show no response to the bump")]
    NoResponse,
    #[error("the shape fit did not converge to finite parameters")]
    ShapeFit,
}

const MIN_AFTER: usize = 4;

/// Evaluate one bump test.
pub fn fit_bump(exp: &BumpExperiment, settings: &BumpSettings) -> Result<BumpFit, BumpError> {
    let (lanes, traverses) = exp.profiles.shape();
    validate(exp, lanes, traverses)?;
    let t0 = exp.bump_start;
    let baseline: Vec<f64> = (0..lanes)
        .map(|m| exp.profiles.row(m).columns(0, t0).mean())
        .collect();
    let after = traverses - t0;
    let dev = DMatrix::from_fn(lanes, after, |m, j| exp.profiles[(m, t0 + j)] - baseline[m]);

    // Late pattern: mean deviation over the last third (at least two traverses).
    let late = (after / 3).max(2).min(after);
    let pattern: Vec<f64> = (0..lanes)
        .map(|m| dev.row(m).columns(after - late, late).mean())
        .collect();
    let pp: f64 = pattern.iter().map(|v| v * v).sum();
    if !(pp.is_finite() && pp > 0.0) {
        return Err(BumpError::NoResponse);
    }
    let s: Vec<f64> = (0..after)
        .map(|j| {
            dev.column(j)
                .iter()
                .zip(&pattern)
                .map(|(a, b)| a * b)
                .sum::<f64>()
                / pp
        })
        .collect();
    let (delay, alpha, _) = dynamics::fit_delay_and_pole(&s, settings.max_delay);

    let r: Vec<f64> = (0..after)
        .map(|j| dynamics::step_response(alpha, delay, j))
        .collect();
    let rr: f64 = r.iter().map(|v| v * v).sum();
    if !(rr.is_finite() && rr > 0.0) {
        return Err(BumpError::NoResponse);
    }
    let steady: Vec<f64> = (0..lanes)
        .map(|m| dev.row(m).iter().zip(&r).map(|(d, r)| d * r).sum::<f64>() / rr)
        .collect();

    let (shape, centres, cost) = fit_shape(&steady, exp, settings)?;
    Ok(BumpFit {
        shape,
        centres: exp.bumps.iter().map(|b| b.zone).zip(centres).collect(),
        dynamics: FirstOrderDelay { alpha, delay },
        steady_profile: steady,
        residual_rms: (cost / lanes as f64).sqrt(),
    })
}

fn validate(exp: &BumpExperiment, lanes: usize, traverses: usize) -> Result<(), BumpError> {
    if exp.bump_start == 0 || exp.bump_start + MIN_AFTER > traverses {
        return Err(BumpError::Traverses {
            bump_start: exp.bump_start,
            traverses,
            min_after: MIN_AFTER,
        });
    }
    if exp.bumps.is_empty() {
        return Err(BumpError::NoBumps);
    }
    for (index, b) in exp.bumps.iter().enumerate() {
        if !(b.step.is_finite() && b.step != 0.0) {
            return Err(BumpError::Step {
                index,
                step: b.step,
            });
        }
        if !(b.nominal_centre >= 0.0 && b.nominal_centre <= lanes as f64 - 1.0) {
            return Err(BumpError::Centre {
                index,
                centre: b.nominal_centre,
                lanes,
            });
        }
    }
    for traverse in 0..traverses {
        for lane in 0..lanes {
            let value = exp.profiles[(lane, traverse)];
            if !value.is_finite() {
                return Err(BumpError::NonFinite {
                    lane,
                    traverse,
                    value,
                });
            }
        }
    }
    Ok(())
}

/// Shared shape + per-zone centres by LM from several width starts; returns the best.
fn fit_shape(
    steady: &[f64],
    exp: &BumpExperiment,
    settings: &BumpSettings,
) -> Result<(Shape, Vec<f64>, f64), BumpError> {
    let lanes = steady.len();
    let steps: Vec<f64> = exp.bumps.iter().map(|b| b.step).collect();
    // Start each centre at the largest |response| near its nominal lane (the gain's sign is
    // unknown: the thesis' die model responds with the opposite sign to the die response model).
    // The response is first averaged over 5 lanes (a matched filter for a bump some lanes wide),
    // so one noisy lane, typically the outermost at a sheet edge, cannot take the start.
    let smooth = |m: usize| {
        let (a, b) = (m.saturating_sub(2), (m + 2).min(lanes - 1));
        (steady[a..=b].iter().sum::<f64>() / (b - a + 1) as f64).abs()
    };
    let centres0: Vec<f64> = exp
        .bumps
        .iter()
        .map(|b| {
            let lo = (b.nominal_centre - settings.search_half_width)
                .floor()
                .max(0.0) as usize;
            let hi =
                ((b.nominal_centre + settings.search_half_width).ceil() as usize).min(lanes - 1);
            (lo..=hi)
                .max_by(|&a, &c| smooth(a).total_cmp(&smooth(c)))
                .unwrap_or(lo) as f64
        })
        .collect();
    let peak = centres0
        .iter()
        .zip(&steps)
        .map(|(&c, s)| steady[c as usize] / s)
        .sum::<f64>()
        / steps.len() as f64;
    let kind = settings.shape;
    let (mut lower, mut upper) = Shape::bounds(kind, lanes as f64);
    let np = lower.len();
    for c in &centres0 {
        lower.push(c - settings.search_half_width);
        upper.push(c + settings.search_half_width);
    }
    let residual = |x: &[f64], r: &mut [f64]| {
        let shape = Shape::from_params(kind, &x[..np]);
        bumped_profile(&shape, &x[np..], &steps, r);
        for (ri, si) in r.iter_mut().zip(steady) {
            *ri -= si;
        }
    };
    let starts: Vec<Shape> = [0.5, 1.0, 2.0, 4.0, 8.0]
        .iter()
        .map(|&w| match kind {
            ShapeKind::Gaussian => Shape::Gaussian {
                gain: peak,
                sigma2: w * w,
            },
            ShapeKind::Industrial => Shape::Industrial {
                gain: peak,
                width: 3.0 * w,
                attenuation: 1.0,
                divergence: 0.1,
            },
        })
        .collect();
    let mut best: Option<(Shape, Vec<f64>, f64)> = None;
    for start in starts {
        let mut x0 = start.params();
        x0.extend_from_slice(&centres0);
        let Some(res) = lm::minimise(residual, &x0, &lower, &upper, lanes, 300) else {
            continue;
        };
        if best.as_ref().is_none_or(|b| res.cost < b.2) {
            let shape = Shape::from_params(kind, &res.params[..np]);
            best = Some((shape, res.params[np..].to_vec(), res.cost));
        }
    }
    let best = best.ok_or(BumpError::ShapeFit)?;
    if best.0.params().iter().chain(&best.1).all(|v| v.is_finite()) && best.0.kind() == kind {
        Ok(best)
    } else {
        Err(BumpError::ShapeFit)
    }
}
