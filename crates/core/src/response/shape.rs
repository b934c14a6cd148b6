//! Spatial response shapes of one zone across the lanes, x = lane − centre.
//!
//! * Gaussian of thesis Eq. 4.2: b(x) = g · exp(−x² / (2σ²)).
//! * Four-parameter industrial shape (Gorinevsky & Gheorghe 2003, used by CD vendors):
//!   b(x) = g/2 · [e^(−a (x + βw)²/w²) cos(π (x + βw)/w) + e^(−a (x − βw)²/w²) cos(π (x − βw)/w)]
//!   with gain g, width w, attenuation a and divergence β; negative side lobes (a < ~1) and a
//!   split peak (β > 0) describe dies whose bolts push melt sideways.
//!
//! Measured profiles are deviations from the scan mean (Eq. 4.3), so a model profile is always
//! made mean-free over the lanes, exactly as Gr is made from G in Eq. 4.4.

use serde::{Deserialize, Serialize};

/// Which shape family to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShapeKind {
    Gaussian,
    Industrial,
}

/// A fitted shape.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Shape {
    /// Peak gain (profile % per set-point %) and width σ² in lanes².
    Gaussian { gain: f64, sigma2: f64 },
    /// Gain, width w (lanes), attenuation a, divergence β.
    Industrial {
        gain: f64,
        width: f64,
        attenuation: f64,
        divergence: f64,
    },
}

impl Shape {
    /// Response at offset `x` lanes from the zone's centre (before mean removal).
    pub fn at(&self, x: f64) -> f64 {
        match *self {
            Shape::Gaussian { gain, sigma2 } => gain * (-x * x / (2.0 * sigma2)).exp(),
            Shape::Industrial {
                gain,
                width,
                attenuation,
                divergence,
            } => {
                let lobe = |s: f64| {
                    let z = (x + s * divergence * width) / width;
                    (-attenuation * z * z).exp() * (std::f64::consts::PI * z).cos()
                };
                0.5 * gain * (lobe(1.0) + lobe(-1.0))
            }
        }
    }

    pub fn gain(&self) -> f64 {
        match *self {
            Shape::Gaussian { gain, .. } | Shape::Industrial { gain, .. } => gain,
        }
    }

    pub fn kind(&self) -> ShapeKind {
        match self {
            Shape::Gaussian { .. } => ShapeKind::Gaussian,
            Shape::Industrial { .. } => ShapeKind::Industrial,
        }
    }
}
