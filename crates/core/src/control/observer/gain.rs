//! The observer gain's maths (thesis §5.2.1), in discrete time: eigenstructure assignment of
//! A − KC (Eq. 5.21–5.27), the indices J₁ and J₂ (Eq. 5.15–5.16) as H∞ norms on the unit
//! circle, and the steady-state Kalman predictor gain (DARE) the design is compared with.

use nalgebra::{Complex, DMatrix};

/// Where each assigned eigenvalue may lie: λ = lo + (hi − lo) sin² z (Eq. 5.23–5.24, read as
/// printed with the bracket after L). Inside (−1, 1), so every z gives a stable observer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EigenRegion {
    pub lo: f64,
    pub hi: f64,
}

impl EigenRegion {
    /// `None` unless −1 < lo < hi < 1.
    pub fn new(lo: f64, hi: f64) -> Option<Self> {
        (lo.is_finite() && hi.is_finite() && -1.0 < lo && lo < hi && hi < 1.0)
            .then_some(Self { lo, hi })
    }

    /// Eq. 5.24.
    pub fn eigenvalue(&self, z: f64) -> f64 {
        self.lo + (self.hi - self.lo) * z.sin().powi(2)
    }
}

/// Why a parameter set gives no observer gain.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum AssignError {
    #[error("λ{index} = {lambda} is (numerically) an eigenvalue of A")]
    EigenvalueOfA { index: usize, lambda: f64 },
    #[error("the eigenvectors V are (numerically) singular (reciprocal condition {rcond:.1e})")]
    SingularEigenvectors { rcond: f64 },
    #[error("the parameters' shapes do not match A ({states} states) and C ({outputs} outputs)")]
    Shape { states: usize, outputs: usize },
}

/// Smallest reciprocal condition of λI − Aᵀ and of V accepted.
const RCOND_MIN: f64 = 1e-10;

/// K (n × p) with eigenvalues `lambdas` of A − KC and the parameter vectors `w` (p × n, column
/// i = wᵢ): vᵢ = −(λᵢI − Aᵀ)⁻¹Cᵀwᵢ (Eq. 5.22), V = [v₁ … vₙ], K = (W V⁻¹)ᵀ (Eq. 5.27), so that
/// (Aᵀ − CᵀKᵀ)vᵢ = λᵢvᵢ (Eq. 5.21). Refused when a λᵢ is an eigenvalue of A or V is singular.
pub fn assign(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    w: &DMatrix<f64>,
    lambdas: &[f64],
) -> Result<DMatrix<f64>, AssignError> {
    let (n, p) = (a.nrows(), c.nrows());
    if a.ncols() != n || c.ncols() != n || w.shape() != (p, n) || lambdas.len() != n {
        return Err(AssignError::Shape {
            states: n,
            outputs: p,
        });
    }
    let at = a.transpose();
    let ct_w = c.transpose() * w;
    let mut v = DMatrix::zeros(n, n);
    for (i, &lambda) in lambdas.iter().enumerate() {
        let m = DMatrix::identity(n, n) * lambda - &at;
        if rcond(&m) < RCOND_MIN {
            return Err(AssignError::EigenvalueOfA { index: i, lambda });
        }
        let vi = m
            .lu()
            .solve(&ct_w.column(i).into_owned())
            .ok_or(AssignError::EigenvalueOfA { index: i, lambda })?;
        v.set_column(i, &(-vi));
    }
    let rc = rcond(&v);
    if rc.is_nan() || rc < RCOND_MIN {
        return Err(AssignError::SingularEigenvectors { rcond: rc });
    }
    let v_inv = v
        .try_inverse()
        .ok_or(AssignError::SingularEigenvectors { rcond: rc })?;
    Ok((w * v_inv).transpose())
}

/// σ_min / σ_max (0 for a matrix with a non-finite entry).
fn rcond(m: &DMatrix<f64>) -> f64 {
    if m.iter().any(|v| !v.is_finite()) {
        return 0.0;
    }
    let s = m.singular_values();
    let (lo, hi) = s.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &x| {
        (lo.min(x), hi.max(x))
    });
    if hi > 0.0 { lo / hi } else { 0.0 }
}

/// Frequencies the H∞ norms are sampled at on [0, π] before the peak is refined.
pub const NORM_GRID: usize = 128;

/// J₁ = sup_ω σ̄(C (e^{jω}I − A + KC)⁻¹) (Eq. 5.15 on the unit circle).
pub fn j1(a: &DMatrix<f64>, c: &DMatrix<f64>, k: &DMatrix<f64>) -> f64 {
    let f = a - k * c;
    peak(|z| {
        let t = transfer(&f, c, z);
        largest_singular_value(&t)
    })
}

/// J₂ = sup_ω σ̄(I − C (e^{jω}I − A + KC)⁻¹K) (Eq. 5.16 on the unit circle).
pub fn j2(a: &DMatrix<f64>, c: &DMatrix<f64>, k: &DMatrix<f64>) -> f64 {
    let f = a - k * c;
    let kc = k.map(|x| Complex::new(x, 0.0));
    let p = c.nrows();
    peak(|z| {
        let t = transfer(&f, c, z) * &kc;
        largest_singular_value(&(DMatrix::identity(p, p) - t))
    })
}

/// C (zI − F)⁻¹, complex p × n (∞ entries if zI − F is singular).
fn transfer(f: &DMatrix<f64>, c: &DMatrix<f64>, z: Complex<f64>) -> DMatrix<Complex<f64>> {
    let n = f.nrows();
    // (zI − F)ᵀ Xᵀ = Cᵀ
    let m = DMatrix::from_fn(n, n, |i, j| {
        let d = if i == j { z } else { Complex::new(0.0, 0.0) };
        d - Complex::new(f[(j, i)], 0.0)
    });
    let ct = c.transpose().map(|x| Complex::new(x, 0.0));
    match m.lu().solve(&ct) {
        Some(x) => x.transpose(),
        None => DMatrix::from_element(c.nrows(), n, Complex::new(f64::INFINITY, 0.0)),
    }
}

fn largest_singular_value(t: &DMatrix<Complex<f64>>) -> f64 {
    if t.iter().any(|v| !(v.re.is_finite() && v.im.is_finite())) {
        return f64::INFINITY;
    }
    if t.nrows() == 1 || t.ncols() == 1 {
        return t.iter().map(|v| v.norm_sqr()).sum::<f64>().sqrt();
    }
    t.singular_values().iter().fold(0.0f64, |m, &s| m.max(s))
}

/// sup over ω ∈ [0, π] of `gain(e^{jω})`: the largest of [`NORM_GRID`] samples, then a golden
/// section search on the two grid intervals beside it (the peak of a rational function between
/// samples this close is single).
fn peak(mut gain: impl FnMut(Complex<f64>) -> f64) -> f64 {
    let at = |w: f64| Complex::from_polar(1.0, w);
    let step = std::f64::consts::PI / (NORM_GRID - 1) as f64;
    let (mut best_i, mut best) = (0, f64::NEG_INFINITY);
    for i in 0..NORM_GRID {
        let g = gain(at(i as f64 * step));
        if !g.is_finite() {
            return f64::INFINITY;
        }
        if g > best {
            (best_i, best) = (i, g);
        }
    }
    let (mut lo, mut hi) = (
        (best_i as f64 - 1.0).max(0.0) * step,
        (best_i as f64 + 1.0).min((NORM_GRID - 1) as f64) * step,
    );
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (hi - r * (hi - lo), lo + r * (hi - lo));
    let (mut g1, mut g2) = (gain(at(x1)), gain(at(x2)));
    for _ in 0..30 {
        if g1 > g2 {
            hi = x2;
            (x2, g2) = (x1, g1);
            x1 = hi - r * (hi - lo);
            g1 = gain(at(x1));
        } else {
            lo = x1;
            (x1, g1) = (x2, g2);
            x2 = lo + r * (hi - lo);
            g2 = gain(at(x2));
        }
    }
    best.max(g1).max(g2)
}

/// The steady-state Kalman predictor gain K = A P Cᵀ (C P Cᵀ + R)⁻¹ for process noise Q and
/// measurement noise R, with P the stabilising solution of the DARE
/// P = A P Aᵀ − A P Cᵀ (C P Cᵀ + R)⁻¹ C P Aᵀ + Q, by fixed-point iteration from P = Q
/// (monotone and convergent for a stable A). `None` if it does not converge.
pub fn kalman_gain(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let mut p = q.clone();
    for _ in 0..100_000 {
        let s = c * &p * c.transpose() + r;
        let s_inv = s.try_inverse()?;
        let apc = a * &p * c.transpose();
        let next = a * &p * a.transpose() - &apc * &s_inv * apc.transpose() + q;
        let change = (&next - &p).abs().max();
        p = next;
        if change <= 1e-13 * p.abs().max().max(1.0) {
            let s_inv = (c * &p * c.transpose() + r).try_inverse()?;
            return Some(a * &p * c.transpose() * s_inv);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Schur;

    fn plant() -> (DMatrix<f64>, DMatrix<f64>) {
        let a = DMatrix::from_row_slice(3, 3, &[0.5, 0.1, 0.0, 0.0, 0.3, 0.2, 0.1, 0.0, 0.7]);
        let c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.5, 0.0, 1.0, 0.0]);
        (a, c)
    }

    fn real_eigenvalues(m: &DMatrix<f64>) -> Vec<f64> {
        let ev = Schur::new(m.clone()).complex_eigenvalues();
        let mut v: Vec<f64> = ev
            .iter()
            .map(|e| {
                assert!(e.im.abs() < 1e-9, "complex eigenvalue {e}");
                e.re
            })
            .collect();
        v.sort_by(f64::total_cmp);
        v
    }

    #[test]
    fn assigned_gain_places_the_eigenvalues_of_a_minus_kc() {
        let (a, c) = plant();
        let w = DMatrix::from_row_slice(2, 3, &[1.0, -0.5, 0.3, 0.2, 1.0, -0.7]);
        let lambdas = [0.1, -0.2, 0.4];
        let k = assign(&a, &c, &w, &lambdas).unwrap();
        let got = real_eigenvalues(&(&a - &k * &c));
        for (g, want) in got.iter().zip([-0.2, 0.1, 0.4]) {
            assert!((g - want).abs() < 1e-9, "{got:?}");
        }
        // A λ on an eigenvalue of A, and a repeated λ (V singular), are refused.
        let ev_a = real_eigenvalues(&a)[0];
        assert!(matches!(
            assign(&a, &c, &w, &[ev_a, 0.1, 0.2]),
            Err(AssignError::EigenvalueOfA { index: 0, .. })
        ));
        let w1 = DMatrix::from_row_slice(2, 3, &[1.0, 1.0, 0.3, 0.2, 0.2, -0.7]);
        assert!(matches!(
            assign(&a, &c, &w1, &[0.1, 0.1, 0.2]),
            Err(AssignError::SingularEigenvectors { .. })
        ));
        let region = EigenRegion::new(-0.5, 0.9).unwrap();
        assert_eq!(region.eigenvalue(0.0), -0.5);
        assert!((region.eigenvalue(std::f64::consts::FRAC_PI_2) - 0.9).abs() < 1e-15);
        assert!(EigenRegion::new(-1.0, 0.5).is_none());
    }

    #[test]
    fn norms_match_closed_forms_of_a_scalar_observer() {
        // Scalar: F = a − kc; J₁ = sup |c/(z − F)| = |c|/(1 − |F|);
        // 1 − ck/(z − F) = (z − a)/(z − F): J₂ = sup |z − a|/|z − F| = (1 + |a|)/(1 − |F|) when
        // a and F have opposite signs (the peak at z = −1), here a = 0.8, F = −0.2.
        let a = DMatrix::from_element(1, 1, 0.8);
        let c = DMatrix::from_element(1, 1, 2.0);
        let k = DMatrix::from_element(1, 1, 0.5);
        assert!((j1(&a, &c, &k) - 2.0 / 0.8).abs() < 1e-9);
        assert!((j2(&a, &c, &k) - 1.8 / 0.8).abs() < 1e-9);
    }

    #[test]
    fn kalman_gain_solves_the_riccati_equation() {
        let (a, c) = plant();
        let q = DMatrix::identity(3, 3);
        let r = DMatrix::identity(2, 2) * 0.5;
        let k = kalman_gain(&a, &c, &q, &r).unwrap();
        // Scalar check: a = 0.9, c = 1, q = r = 1 → p² − 0.81p − 1 = 0 (p = a²p − a²p²/(p+1) + 1).
        let ks = kalman_gain(
            &DMatrix::from_element(1, 1, 0.9),
            &DMatrix::from_element(1, 1, 1.0),
            &DMatrix::from_element(1, 1, 1.0),
            &DMatrix::from_element(1, 1, 1.0),
        )
        .unwrap();
        let p = (0.81 + (0.81f64 * 0.81 + 4.0).sqrt()) / 2.0;
        assert!((ks[(0, 0)] - 0.9 * p / (p + 1.0)).abs() < 1e-10);
        // The observer it gives is stable.
        let f = &a - &k * &c;
        assert!(f.complex_eigenvalues().iter().all(|e| e.norm() < 1.0));
    }
}
