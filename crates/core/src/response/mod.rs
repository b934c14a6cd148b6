//! The industrial die response model of thesis §4.2.1 (Eq. 4.1–4.4) and §5.1 (Eq. 5.1–5.2).
//!
//! `y(t) = z^-d g(z^-1) kp Gr u(t)`: a Gaussian spatial response per zone, made mean-free
//! (Gr = G minus its column means, Eq. 4.4) so that the die redistributes the melt but does not
//! change the mean thickness, and a first-order-plus-delay temporal response
//! `g(z^-1) = (1 − α) / (1 − α z^-1)`. Used by the HIL plant; the controllers' `ControlModel` builds
//! the same G on its straight line or on an identified centre table.

pub mod shape;

use nalgebra::DMatrix;

/// Spatial part of the response: how each zone's actuator spreads over the measurement lanes.
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialResponse {
    /// Number of actuator zones N.
    pub zones: usize,
    /// Number of measurement lanes M.
    pub lanes: usize,
    /// Lanes per zone c (Eq. 4.2 uses 5).
    pub lanes_per_zone: f64,
    /// Width parameter σ² of the Gaussian, in lanes² (thesis: 5.5).
    pub sigma2: f64,
    /// Centre of zone n (0-based) is at lane `c·(n + 1) + centre_offset − 1` (0-based lane index).
    /// Thesis Eq. 4.2 is offset 0 (zone 1 centred on lane 5); the shipped configs centre each zone
    /// on its own block of c lanes, offset `−(c − 1)/2`.
    pub centre_offset: f64,
}

impl SpatialResponse {
    /// The thesis' real-life size: 49 zones, 245 lanes, c = 5, σ² = 5.5, zones centred on their lanes.
    pub fn thesis_49() -> Self {
        Self {
            zones: 49,
            lanes: 245,
            lanes_per_zone: 5.0,
            sigma2: 5.5,
            centre_offset: -2.0,
        }
    }

    /// Lane index (0-based, fractional) at which zone `n` (0-based) has its peak.
    pub fn centre_lane(&self, n: usize) -> f64 {
        self.lanes_per_zone * (n as f64 + 1.0) + self.centre_offset - 1.0
    }

    /// G of Eq. 4.2 (M × N).
    pub fn g(&self) -> DMatrix<f64> {
        gaussian_g(self.lanes, self.zones, self.sigma2, |n| self.centre_lane(n))
    }

    /// Gr: G with each column's mean removed (Eq. 4.4), so every column sums to zero.
    pub fn gr(&self) -> DMatrix<f64> {
        mean_free(self.g())
    }
}

/// G of Eq. 4.2 (M × N): a Gaussian of width σ² per zone, peaking at lane `centre(n)`.
pub fn gaussian_g(
    lanes: usize,
    zones: usize,
    sigma2: f64,
    centre: impl Fn(usize) -> f64,
) -> DMatrix<f64> {
    DMatrix::from_fn(lanes, zones, |m, n| {
        let d = m as f64 - centre(n);
        (-d * d / (2.0 * sigma2)).exp()
    })
}

/// Gr of Eq. 4.4 from G: each column's mean removed, so the die redistributes but adds nothing.
pub fn mean_free(mut g: DMatrix<f64>) -> DMatrix<f64> {
    for mut col in g.column_iter_mut() {
        let mean = col.mean();
        col.add_scalar_mut(-mean);
    }
    g
}

/// First-order-plus-delay dynamics of Eq. 5.1–5.2, in traverses (the controller's sample time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstOrderDelay {
    /// Pole α of g(z^-1) = (1 − α)/(1 − α z^-1), 0 ≤ α < 1.
    pub alpha: f64,
    /// Pure delay d in samples.
    pub delay: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gr_columns_are_mean_free() {
        let s = SpatialResponse::thesis_49();
        let gr = s.gr();
        for col in gr.column_iter() {
            assert!(col.sum().abs() < 1e-9);
        }
    }

    #[test]
    fn peak_of_zone_sits_on_its_centre_lane() {
        let s = SpatialResponse::thesis_49();
        let g = s.g();
        let col = g.column(2);
        let (imax, _) = col.argmax();
        assert_eq!(imax, 12, "zone 3 (0-based 2) peaks at lane 13 (0-based 12)");
        // A +10 % move on one zone gives about kp·10 = 1.5 % at its centre (less the column mean).
        let peak = 0.15 * 10.0 * s.gr()[(12, 2)];
        assert!((peak - 1.5).abs() < 0.1, "peak {peak}");
    }
}
