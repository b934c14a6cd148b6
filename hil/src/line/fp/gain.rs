//! kg·Gr, the die's response of each lane's viscosity factor to each zone (Eq. 3.34, 4.5), kept
//! as what it is: a band plus one value per column. A zone's Gaussian (Eq. 4.1) reaches a few
//! lanes; Gr removes each column's mean (Eq. 4.4), so far from the zone every lane of the column
//! holds the same value, −kg·μ. The die's step multiplies by kg·Gr every MD step: dense it costs
//! lanes × zones products (quadratic in the line's size), banded lanes × reach.

use nalgebra::DMatrix;

/// kg·Gr as `tail[n]` per zone plus, per lane, a run of zones where the entry differs from it.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct DieGain {
    zones: usize,
    /// Per zone: the value its column holds away from its band (the column's far-lane value).
    tail: Vec<f64>,
    /// Per lane: first zone of its run.
    first: Vec<usize>,
    /// Per lane: where its run starts in `run`; `lanes + 1` entries.
    offset: Vec<usize>,
    /// kg·Gr − tail over each lane's run, lane after lane.
    run: Vec<f64>,
}

impl DieGain {
    /// From Gr (lanes × zones) and kg. Only entries exactly equal to their column's tail are left
    /// out of the runs, so the product equals the dense one up to the order of the additions.
    pub(super) fn new(gr: &DMatrix<f64>, kg: f64) -> Self {
        let (lanes, zones) = gr.shape();
        let entry = |j: usize, n: usize| kg * gr[(j, n)];
        // The lane farthest from the column's peak: the first or the last.
        let tail: Vec<f64> = (0..zones)
            .map(|n| {
                let peak = (0..lanes)
                    .max_by(|&a, &b| entry(a, n).abs().total_cmp(&entry(b, n).abs()))
                    .unwrap_or(0);
                let far = if peak < lanes / 2 {
                    lanes.saturating_sub(1)
                } else {
                    0
                };
                if lanes == 0 { 0.0 } else { entry(far, n) }
            })
            .collect();
        let (mut first, mut offset, mut run) = (Vec::new(), vec![0], Vec::new());
        for j in 0..lanes {
            let differs = |n: &usize| entry(j, *n) != tail[*n];
            let lo = (0..zones).find(differs).unwrap_or(0);
            let hi = (0..zones).rev().find(differs).map_or(lo, |n| n + 1);
            first.push(lo);
            run.extend((lo..hi).map(|n| entry(j, n) - tail[n]));
            offset.push(run.len());
        }
        Self {
            zones,
            tail,
            first,
            offset,
            run,
        }
    }

    /// out[j] = Σₙ kg·Gr[j, n]·x[n]. Does not allocate.
    pub(super) fn apply(&self, x: &[f64], out: &mut [f64]) {
        let shared: f64 = self.tail.iter().zip(x).map(|(t, v)| t * v).sum();
        for (j, o) in out.iter_mut().enumerate() {
            let run = &self.run[self.offset[j]..self.offset[j + 1]];
            let xs = &x[self.first[j]..self.first[j] + run.len()];
            *o = shared + run.iter().zip(xs).map(|(g, v)| g * v).sum::<f64>();
        }
    }

    /// The widest run of zones any lane has (the band's width).
    #[cfg(test)]
    pub(super) fn reach(&self) -> usize {
        self.offset
            .windows(2)
            .map(|w| w[1] - w[0])
            .max()
            .unwrap_or(0)
            .min(self.zones)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use filmcd_core::response::{gaussian_g, mean_free};

    #[test]
    fn the_banded_product_equals_the_dense_one_and_keeps_a_narrow_band() {
        let (lanes, zones) = (245, 49);
        let gr = mean_free(gaussian_g(lanes, zones, 5.5, |n| 2.0 + 5.0 * n as f64));
        let kg = 0.37;
        let g = DieGain::new(&gr, kg);
        let x: Vec<f64> = (0..zones).map(|n| ((n * 7) % 11) as f64 - 5.0).collect();
        let mut out = vec![0.0; lanes];
        g.apply(&x, &mut out);
        let dense = &gr * nalgebra::DVector::from_column_slice(&x) * kg;
        for (a, b) in out.iter().zip(dense.iter()) {
            assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{a} vs {b}");
        }
        assert!(g.reach() < zones / 3, "band of {} zones", g.reach());
    }

    #[test]
    fn a_column_without_a_constant_tail_stays_dense_and_exact() {
        let gr = DMatrix::from_fn(6, 3, |j, n| (j * 3 + n) as f64 + 1.0);
        let g = DieGain::new(&gr, 2.0);
        let x = [1.0, -2.0, 0.5];
        let mut out = [0.0; 6];
        g.apply(&x, &mut out);
        let dense = &gr * nalgebra::DVector::from_column_slice(&x) * 2.0;
        for (a, b) in out.iter().zip(dense.iter()) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }
}
