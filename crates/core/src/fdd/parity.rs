//! The stacked matrices of the parity relation (thesis §6.1): over a window of s + 1 samples,
//! Y(k) − H U(k) = W x(k−s) + L N(k) + M F(k) (Eq. 6.12), with
//!
//! - W = [C; CA; …; CA^s] (Eq. 6.5),
//! - H block lower-triangular with D on the diagonal and C A^(i−j−1) B below it (Eq. 6.4),
//! - L as H with {B, D} → {I, 0} (the unknown inputs d(k) of Eq. 6.11 enter every state),
//! - M as H with {B, D} → {R₁, R₂} (the fault distribution of Eq. 6.10),
//! - Z = [W L] (Eq. 6.15).
//!
//! Stacks are oldest sample first (Eq. 6.7–6.8): block row i is time k − s + i.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use crate::model::StateSpaceModel;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ParityError {
    #[error("fdd.window: must be at least 1 traverse, got {0}")]
    Window(usize),
    #[error("fdd.fault: {which} has {got} rows, the model needs {expected}")]
    FaultShape {
        which: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("fdd.fault: R₁ and R₂ must have the same number of fault channels ({r1} vs {r2})")]
    FaultChannels { r1: usize, r2: usize },
    #[error(
        "fdd.window: no parity space — the {rows} stacked outputs are all used by W (rank {rank}); lengthen the window"
    )]
    NoParitySpace { rows: usize, rank: usize },
    #[error("fdd: the SVD of W did not converge")]
    Svd,
}

/// How faults enter the model (Eq. 6.10): R₁ (states × faults) and R₂ (outputs × faults).
#[derive(Debug, Clone, PartialEq)]
pub struct FaultDistribution {
    pub r1: DMatrix<f64>,
    pub r2: DMatrix<f64>,
}

impl FaultDistribution {
    /// A sensor fault (Eq. 6.31): R₁ = 0, R₂ = I — faults in the measurement, not the states.
    pub fn sensor(model: &StateSpaceModel) -> Self {
        let l = model.outputs();
        Self {
            r1: DMatrix::zeros(model.states(), l),
            r2: DMatrix::identity(l, l),
        }
    }

    /// A fault on actuator `i` (Eq. 6.32–6.33): R₁ = column i of B, R₂ = column i of D — the
    /// fault adds to u_i.
    pub fn actuator(model: &StateSpaceModel, i: usize) -> Self {
        Self {
            r1: model.b().columns(i, 1).into_owned(),
            r2: model.d().columns(i, 1).into_owned(),
        }
    }
}

/// W, H, L and the model they were built from, for one window s.
#[derive(Debug, Clone, PartialEq)]
pub struct ParitySpace {
    window: usize,
    w: DMatrix<f64>,
    h: DMatrix<f64>,
    l: DMatrix<f64>,
    /// C A^j for j = 0..=s, kept to build M for any fault distribution.
    ca: Vec<DMatrix<f64>>,
}

impl ParitySpace {
    pub fn new(model: &StateSpaceModel, window: usize) -> Result<Self, ParityError> {
        if window == 0 {
            return Err(ParityError::Window(window));
        }
        let mut ca = Vec::with_capacity(window + 1);
        ca.push(model.c().clone());
        for j in 1..=window {
            let next = &ca[j - 1] * model.a();
            ca.push(next);
        }
        let (l_out, n) = (model.outputs(), model.states());
        let mut w = DMatrix::zeros(l_out * (window + 1), n);
        for (i, m) in ca.iter().enumerate() {
            w.view_mut((i * l_out, 0), (l_out, n)).copy_from(m);
        }
        let h = toeplitz(&ca, window, model.b(), model.d());
        let l = toeplitz(
            &ca,
            window,
            &DMatrix::identity(n, n),
            &DMatrix::zeros(l_out, n),
        );
        Ok(Self {
            window,
            w,
            h,
            l,
            ca,
        })
    }

    pub fn window(&self) -> usize {
        self.window
    }
    /// Eq. 6.5.
    pub fn w(&self) -> &DMatrix<f64> {
        &self.w
    }
    /// Eq. 6.4.
    pub fn h(&self) -> &DMatrix<f64> {
        &self.h
    }
    /// L of Eq. 6.12.
    pub fn l(&self) -> &DMatrix<f64> {
        &self.l
    }

    /// M of Eq. 6.12 for a fault distribution.
    pub fn m(&self, fault: &FaultDistribution) -> Result<DMatrix<f64>, ParityError> {
        let (l_out, n) = (self.ca[0].nrows(), self.ca[0].ncols());
        if fault.r1.nrows() != n {
            return Err(ParityError::FaultShape {
                which: "R₁",
                expected: n,
                got: fault.r1.nrows(),
            });
        }
        if fault.r2.nrows() != l_out {
            return Err(ParityError::FaultShape {
                which: "R₂",
                expected: l_out,
                got: fault.r2.nrows(),
            });
        }
        if fault.r1.ncols() != fault.r2.ncols() {
            return Err(ParityError::FaultChannels {
                r1: fault.r1.ncols(),
                r2: fault.r2.ncols(),
            });
        }
        Ok(toeplitz(&self.ca, self.window, &fault.r1, &fault.r2))
    }

    /// Z = [W L] of Eq. 6.15.
    pub fn z(&self) -> DMatrix<f64> {
        let mut z = DMatrix::zeros(self.w.nrows(), self.w.ncols() + self.l.ncols());
        z.columns_mut(0, self.w.ncols()).copy_from(&self.w);
        z.columns_mut(self.w.ncols(), self.l.ncols())
            .copy_from(&self.l);
        z
    }

    /// An orthonormal basis (columns) of the left null space of W: every p = N q has pᵀW = 0,
    /// so the residual does not see the unknown state x(k−s) (Eq. 6.6), and ‖p‖ = ‖q‖.
    pub fn parity_basis(&self) -> Result<DMatrix<f64>, ParityError> {
        left_null_space(&self.w)
    }
}

/// Block lower-triangular stack with `diag` on the diagonal and C A^(i−j−1) `below` under it
/// (the shape shared by H, L and M).
fn toeplitz(
    ca: &[DMatrix<f64>],
    s: usize,
    below: &DMatrix<f64>,
    diag: &DMatrix<f64>,
) -> DMatrix<f64> {
    let (rows, cols) = (diag.nrows(), diag.ncols());
    let markov: Vec<DMatrix<f64>> = ca[..s].iter().map(|m| m * below).collect();
    let mut t = DMatrix::zeros(rows * (s + 1), cols * (s + 1));
    for i in 0..=s {
        t.view_mut((i * rows, i * cols), (rows, cols))
            .copy_from(diag);
        for j in 0..i {
            t.view_mut((i * rows, j * cols), (rows, cols))
                .copy_from(&markov[i - j - 1]);
        }
    }
    t
}

/// Relative singular-value level below which a direction of W counts as null.
const RANK_TOLERANCE: f64 = 1e-9;

/// Orthonormal columns spanning {p : pᵀ W = 0}.
pub fn left_null_space(w: &DMatrix<f64>) -> Result<DMatrix<f64>, ParityError> {
    let rows = w.nrows();
    // Padding W with zero columns to at least as many columns as rows makes the SVD return
    // all `rows` left singular vectors, not only the first ncols.
    let mut padded = DMatrix::zeros(rows, w.ncols() + rows);
    padded.columns_mut(0, w.ncols()).copy_from(w);
    let svd = padded
        .try_svd(true, false, 1e-15, 10_000)
        .ok_or(ParityError::Svd)?;
    let u = svd.u.ok_or(ParityError::Svd)?;
    let largest = svd.singular_values.max();
    let null: Vec<usize> = (0..rows)
        .filter(|&i| svd.singular_values[i] <= RANK_TOLERANCE * largest.max(f64::MIN_POSITIVE))
        .collect();
    if null.is_empty() {
        return Err(ParityError::NoParitySpace { rows, rank: rows });
    }
    Ok(DMatrix::from_fn(rows, null.len(), |r, c| u[(r, null[c])]))
}

/// J₁ = ‖pᵀZ‖ (Eq. 6.17) and J₂ = −‖pᵀM‖ (Eq. 6.19) of one parity vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Indices {
    pub j1: f64,
    pub j2: f64,
}

impl Indices {
    pub fn of(p: &DVector<f64>, z: &DMatrix<f64>, m: &DMatrix<f64>) -> Self {
        Self {
            j1: (z.transpose() * p).norm(),
            j2: -(m.transpose() * p).norm(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> StateSpaceModel {
        let a = DMatrix::from_row_slice(3, 3, &[0.5, 0.1, 0.0, 0.0, 0.6, 0.2, 0.0, 0.0, 0.3]);
        let b = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 0.5, 0.5]);
        let c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 1.0, 0.0, 1.0, 0.0]);
        StateSpaceModel::new(
            a,
            b,
            c,
            DMatrix::zeros(2, 2),
            DVector::zeros(2),
            DVector::zeros(2),
        )
        .unwrap()
    }

    #[test]
    fn stacks_satisfy_eq_6_3_and_the_parity_basis_removes_the_state() {
        let m = model();
        let s = 3;
        let ps = ParitySpace::new(&m, s).unwrap();
        let n = ps.parity_basis().unwrap();
        assert_eq!(n.ncols(), 2 * (s + 1) - 3);
        assert!((n.transpose() * ps.w()).amax() < 1e-12);
        assert!((n.transpose() * &n - DMatrix::identity(n.ncols(), n.ncols())).amax() < 1e-12);
        // Simulate from a non-zero state: Y − H U = W x(k−s) sample by sample (Eq. 6.3).
        let x0 = DVector::from_vec(vec![1.0, -2.0, 0.5]);
        let u = DMatrix::from_fn(2, s + 1, |i, k| ((i + 2 * k) as f64).sin());
        let y = m.simulate(&u, &x0).unwrap();
        let stack = |v: &DMatrix<f64>| DVector::from_iterator(v.len(), v.iter().copied());
        let lhs = stack(&y) - ps.h() * stack(&u);
        assert!((lhs - ps.w() * x0).amax() < 1e-12);
    }

    #[test]
    fn actuator_m_is_h_restricted_to_its_input_and_sensor_m_is_identity() {
        let m = model();
        let ps = ParitySpace::new(&m, 2).unwrap();
        let mi = ps.m(&FaultDistribution::actuator(&m, 1)).unwrap();
        for t in 0..3 {
            assert_eq!(mi.column(t), ps.h().column(2 * t + 1));
        }
        let ms = ps.m(&FaultDistribution::sensor(&m)).unwrap();
        assert_eq!(ms, DMatrix::identity(6, 6));
        let p = DVector::from_element(6, 0.5);
        assert!((Indices::of(&p, &ps.z(), &ms).j2 + p.norm()).abs() < 1e-12);
    }
}
