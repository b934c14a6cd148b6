//! The method of inequalities with moving boundaries (thesis §6.2, Eq. 6.20–6.30) on the
//! indices of one generator, and the analytic optimum the genetic search is checked against.
//!
//! The search works on unit-length parity vectors p = N q (N the parity basis, ‖q‖ = 1), so
//! J₁² = qᵀ Q_z q and Ĵ₂² = qᵀ Q_m q with Q_z = NᵀZZᵀN and Q_m = NᵀMMᵀN: a [`TradeOff`].
//!
//! **Sign of φ₂.** Eq. 6.22 normalises φᵢ = Jᵢ/εᵢ, but J₂ = −‖pᵀM‖ and its bound ε₂ are
//! negative, and dividing J₂ ≤ ε₂ by ε₂ < 0 reverses it. The sign-consistent form used here is
//! φ₂ = ε₂/J₂ = |ε₂|/‖pᵀM‖, so φ₂ ≤ 1 ⇔ J₂ ≤ ε₂ as Eq. 6.23 intends.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

use super::parity::Indices;

/// The bounds of Eq. 6.20: J₁ ≤ ε₁ (> 0) and J₂ ≤ ε₂ (< 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub eps1: f64,
    pub eps2: f64,
}

impl Bounds {
    /// (φ₁, φ₂) of Eq. 6.22 (φ₂ in the sign-consistent form above).
    pub fn phi(&self, ix: Indices) -> (f64, f64) {
        let phi2 = if ix.j2 < 0.0 {
            self.eps2 / ix.j2
        } else {
            f64::INFINITY
        };
        (ix.j1 / self.eps1, phi2)
    }

    /// ε₁ must be positive and ε₂ negative, both finite (Eq. 6.20–6.21).
    pub fn check(&self) -> Result<(), String> {
        if !(self.eps1.is_finite() && self.eps1 > 0.0) {
            return Err(format!(
                "eps1 must be a positive finite number, got {}",
                self.eps1
            ));
        }
        if !(self.eps2.is_finite() && self.eps2 < 0.0) {
            return Err(format!(
                "eps2 must be a negative finite number, got {}",
                self.eps2
            ));
        }
        Ok(())
    }

    /// Δ = max φᵢ (Eq. 6.26, 6.28), the score the search minimises; Δ ≤ 1 meets both bounds.
    pub fn delta(&self, ix: Indices) -> f64 {
        let (a, b) = self.phi(ix);
        a.max(b)
    }
}

/// J₁ below this fraction of the largest J₁ on the unit sphere counts as decoupled: the floor
/// of ε₁, so a perfectly decoupled optimum (J₁ = 0, as for the gauge, whose Ĵ₂ ≡ 1) does not
/// make ε₁ = 0 and every finite search fail Eq. 6.20.
pub const DECOUPLED: f64 = 1e-2;

/// How the designer's bounds are chosen (Eq. 6.21: no lower than the attainable).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BoundRule {
    /// ε₁ = slack · max(J₁(p★), floor), ε₂ = J₂(p★) / slack, at p★ the unit vector with the best ratio
    /// ‖pᵀM‖/‖pᵀZ‖ (the generalised eigenvector). With slack 1 the optimum is Δ = 1, reached
    /// at p★ itself: no unit p improves one index without losing the other there.
    RatioOptimum { slack: f64 },
    /// The designer's own ε₁ and ε₂.
    Fixed(Bounds),
}

impl Default for BoundRule {
    fn default() -> Self {
        Self::RatioOptimum { slack: 1.0 }
    }
}

/// The two quadratic forms of one generator on its search coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct TradeOff {
    pub qz: DMatrix<f64>,
    pub qm: DMatrix<f64>,
}

impl TradeOff {
    /// From a parity basis N (rows × k), Z and M: Q_z = NᵀZZᵀN, Q_m = NᵀMMᵀN.
    pub fn new(basis: &DMatrix<f64>, z: &DMatrix<f64>, m: &DMatrix<f64>) -> Self {
        let nz = basis.transpose() * z;
        let nm = basis.transpose() * m;
        Self {
            qz: &nz * nz.transpose(),
            qm: &nm * nm.transpose(),
        }
    }

    pub fn dim(&self) -> usize {
        self.qz.nrows()
    }

    /// J₁, J₂ of q scaled to unit length (q itself may have any length; zero gives NaN).
    pub fn indices(&self, q: &[f64]) -> Indices {
        let norm2: f64 = q.iter().map(|v| v * v).sum();
        Indices {
            j1: (quadratic(&self.qz, q) / norm2).max(0.0).sqrt(),
            j2: -(quadratic(&self.qm, q) / norm2).max(0.0).sqrt(),
        }
    }

    /// The unit q with the largest Ĵ₂/J₁ (generalised eigenvector of (Q_m, Q_z); Q_z is
    /// regularised by 1e-12 of its trace so a perfectly decoupled direction stays finite).
    pub fn ratio_optimum(&self) -> DVector<f64> {
        let k = self.dim();
        let reg = 1e-12 * self.qz.trace().max(f64::MIN_POSITIVE);
        let qz = &self.qz + DMatrix::identity(k, k) * reg;
        let Some(chol) = qz.cholesky() else {
            return DVector::from_element(k, 1.0 / (k as f64).sqrt());
        };
        let l = chol.l();
        let linv = l
            .clone()
            .try_inverse()
            .unwrap_or_else(|| DMatrix::identity(k, k));
        let s = &linv * &self.qm * linv.transpose();
        let eig = SymmetricEigen::new((&s + s.transpose()) * 0.5);
        let top = eig.eigenvalues.imax();
        let q = linv.transpose() * eig.eigenvectors.column(top);
        q.normalize()
    }

    /// The bounds a rule gives for this trade-off.
    pub fn bounds(&self, rule: BoundRule) -> Bounds {
        match rule {
            BoundRule::Fixed(b) => b,
            BoundRule::RatioOptimum { slack } => {
                let q = self.ratio_optimum();
                let ix = self.indices(q.as_slice());
                let j1_max = SymmetricEigen::new(self.qz.clone())
                    .eigenvalues
                    .max()
                    .max(0.0)
                    .sqrt();
                let floor = DECOUPLED * j1_max.max(f64::MIN_POSITIVE);
                Bounds {
                    eps1: slack * ix.j1.max(floor),
                    eps2: ix.j2.min(-f64::MIN_POSITIVE) / slack,
                }
            }
        }
    }

    /// The unit q minimising Δ (Eq. 6.26) exactly. The Pareto front of (J₁, Ĵ₂) on the unit
    /// sphere is the set of lowest eigenvectors of Q_z − λ Q_m, λ ≥ 0 (the image of a sphere of
    /// dimension ≥ 3 under two quadratic forms is convex, so the scalarisation reaches all of
    /// it); along it φ₁ rises and φ₂ falls with λ, so the minimax is where they cross, found by
    /// bisection on λ and, where the lowest eigenvalue is double, on the circle between the two
    /// eigenvectors.
    pub fn analytic_minimax(&self, bounds: Bounds) -> (DVector<f64>, f64) {
        let delta = |q: &DVector<f64>| bounds.delta(self.indices(q.as_slice()));
        let lowest = |lambda: f64| -> DVector<f64> {
            let m = &self.qz - &self.qm * lambda;
            let eig = SymmetricEigen::new((&m + m.transpose()) * 0.5);
            eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned()
        };
        let gap = |q: &DVector<f64>| {
            let (a, b) = bounds.phi(self.indices(q.as_slice()));
            a - b
        };
        let scale = self.qz.trace().max(f64::MIN_POSITIVE) / self.qm.trace().max(f64::MIN_POSITIVE);
        let (mut lo, mut hi) = (0.0, scale);
        let mut q_lo = lowest(lo);
        let mut best = (delta(&q_lo), q_lo.clone());
        let mut q_hi = lowest(hi);
        for _ in 0..80 {
            if gap(&q_hi) >= 0.0 {
                break;
            }
            lo = hi;
            q_lo = q_hi;
            hi *= 4.0;
            q_hi = lowest(hi);
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            let q = lowest(mid);
            if gap(&q) < 0.0 {
                lo = mid;
                q_lo = q;
            } else {
                hi = mid;
                q_hi = q;
            }
        }
        for q in [&q_lo, &q_hi] {
            let d = delta(q);
            if d < best.0 {
                best = (d, q.clone());
            }
        }
        // Across a double eigenvalue the front is a straight segment between the two vectors.
        for i in 0..=1000 {
            let t = std::f64::consts::PI * f64::from(i) / 1000.0;
            let q = &q_lo * t.cos() + &q_hi * t.sin();
            if q.norm() > 1e-9 {
                let d = delta(&q);
                if d < best.0 {
                    best = (d, q.normalize());
                }
            }
        }
        (best.1.normalize(), best.0)
    }
}

/// qᵀ Q q without allocating (the genetic search calls this 2000 times per generator).
fn quadratic(m: &DMatrix<f64>, q: &[f64]) -> f64 {
    let k = q.len();
    let mut sum = 0.0;
    for j in 0..k {
        let col = m.column(j);
        let mut acc = 0.0;
        for i in 0..k {
            acc += col[i] * q[i];
        }
        sum += acc * q[j];
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trade_off() -> TradeOff {
        let a = DMatrix::from_fn(4, 6, |i, j| ((i * 7 + j * 3) as f64).sin());
        let b = DMatrix::from_fn(4, 2, |i, j| ((i + 5 * j) as f64).cos());
        TradeOff {
            // The identity keeps J₁ of every direction above the decoupling floor.
            qz: &a * a.transpose() + DMatrix::identity(4, 4) * 0.5,
            qm: &b * b.transpose(),
        }
    }

    #[test]
    fn phi2_is_at_most_one_exactly_when_j2_meets_its_bound() {
        let b = Bounds {
            eps1: 1.0,
            eps2: -2.0,
        };
        assert!(b.phi(Indices { j1: 0.5, j2: -3.0 }).1 < 1.0);
        assert!(b.phi(Indices { j1: 0.5, j2: -1.0 }).1 > 1.0);
        assert_eq!(b.delta(Indices { j1: 0.5, j2: -4.0 }), 0.5);
    }

    #[test]
    fn analytic_minimax_is_no_worse_than_any_sampled_unit_vector() {
        let t = trade_off();
        let bounds = t.bounds(BoundRule::RatioOptimum { slack: 1.3 });
        let (q, d) = t.analytic_minimax(bounds);
        assert!((q.norm() - 1.0).abs() < 1e-12);
        assert!(d < 1.0, "slack 1.3 leaves room: Δ {d}");
        for i in 0..5000 {
            let v: Vec<f64> = (0..4)
                .map(|j| ((i * 13 + j * 29) as f64 * 0.37).sin())
                .collect();
            assert!(bounds.delta(t.indices(&v)) >= d - 1e-9);
        }
    }

    #[test]
    fn with_slack_one_the_ratio_optimum_has_delta_one() {
        let t = trade_off();
        let bounds = t.bounds(BoundRule::default());
        let q = t.ratio_optimum();
        assert!((bounds.delta(t.indices(q.as_slice())) - 1.0).abs() < 1e-9);
        let (_, d) = t.analytic_minimax(bounds);
        assert!((d - 1.0).abs() < 1e-6, "Δ★ {d}");
    }
}
