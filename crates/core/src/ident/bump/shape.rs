//! The shape families' parameter vectors and bounds for the Levenberg–Marquardt fit, and the
//! bumped profile a fitted shape predicts (the shapes themselves are `crate::response::shape`).

use crate::response::shape::{Shape, ShapeKind};

impl Shape {
    /// Parameter vector for the optimiser.
    pub(crate) fn params(&self) -> Vec<f64> {
        match *self {
            Shape::Gaussian { gain, sigma2 } => vec![gain, sigma2],
            Shape::Industrial {
                gain,
                width,
                attenuation,
                divergence,
            } => vec![gain, width, attenuation, divergence],
        }
    }

    pub(crate) fn from_params(kind: ShapeKind, p: &[f64]) -> Shape {
        match kind {
            ShapeKind::Gaussian => Shape::Gaussian {
                gain: p[0],
                sigma2: p[1],
            },
            ShapeKind::Industrial => Shape::Industrial {
                gain: p[0],
                width: p[1],
                attenuation: p[2],
                divergence: p[3],
            },
        }
    }

    /// Box bounds (lower, upper) for the optimiser; `lanes` bounds the width.
    pub(crate) fn bounds(kind: ShapeKind, lanes: f64) -> (Vec<f64>, Vec<f64>) {
        match kind {
            ShapeKind::Gaussian => (vec![-1e6, 0.05], vec![1e6, lanes * lanes]),
            ShapeKind::Industrial => (vec![-1e6, 0.5, 0.0, 0.0], vec![1e6, lanes, 20.0, 2.0]),
        }
    }
}

/// Mean-free profile over `out.len()` lanes of zones at `centres` moved by `steps`.
pub fn bumped_profile(shape: &Shape, centres: &[f64], steps: &[f64], out: &mut [f64]) {
    for (m, v) in out.iter_mut().enumerate() {
        *v = centres
            .iter()
            .zip(steps)
            .map(|(c, s)| s * shape.at(m as f64 - c))
            .sum();
    }
    let mean = out.iter().sum::<f64>() / out.len().max(1) as f64;
    out.iter_mut().for_each(|v| *v -= mean);
}
