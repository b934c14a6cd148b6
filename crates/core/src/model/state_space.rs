//! Discrete state-space model x(k+1) = A x(k) + B (u(k) − u₀), y(k) = C x(k) + D (u(k) − u₀) + y₀
//! (thesis Eq. B.1 in discrete time, with the operating point the data were taken about).

use nalgebra::{Complex, DMatrix, DVector, Schur};
use thiserror::Error;

/// Why a state-space model could not be built or analysed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    #[error("model.{matrix}: expected {expected_rows}×{expected_cols}, got {rows}×{cols}")]
    Shape {
        matrix: &'static str,
        expected_rows: usize,
        expected_cols: usize,
        rows: usize,
        cols: usize,
    },
    #[error("model.{matrix}: entry ({row}, {col}) is not finite ({value})")]
    NonFinite {
        matrix: &'static str,
        row: usize,
        col: usize,
        value: f64,
    },
    #[error("model: the eigenvalue iteration on A did not converge")]
    EigenvaluesDidNotConverge,
    #[error("model: input has {got} channels, the model has {expected}")]
    InputChannels { expected: usize, got: usize },
}

/// A validated discrete-time LTI model with its operating point.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpaceModel {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
    input_offset: DVector<f64>,
    output_offset: DVector<f64>,
}

impl StateSpaceModel {
    /// Checks shapes (A n×n, B n×m, C l×n, D l×m, offsets m and l) and finiteness.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
        input_offset: DVector<f64>,
        output_offset: DVector<f64>,
    ) -> Result<Self, ModelError> {
        let n = a.nrows();
        let m = b.ncols();
        let l = c.nrows();
        check_shape("a", &a, n, n)?;
        check_shape("b", &b, n, m)?;
        check_shape("c", &c, l, n)?;
        check_shape("d", &d, l, m)?;
        check_shape("input_offset", &input_offset, m, 1)?;
        check_shape("output_offset", &output_offset, l, 1)?;
        for (name, mat) in [("a", &a), ("b", &b), ("c", &c), ("d", &d)] {
            check_finite(name, mat)?;
        }
        check_finite("input_offset", &input_offset)?;
        check_finite("output_offset", &output_offset)?;
        Ok(Self {
            a,
            b,
            c,
            d,
            input_offset,
            output_offset,
        })
    }

    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }
    pub fn b(&self) -> &DMatrix<f64> {
        &self.b
    }
    pub fn c(&self) -> &DMatrix<f64> {
        &self.c
    }
    pub fn d(&self) -> &DMatrix<f64> {
        &self.d
    }
    pub fn input_offset(&self) -> &DVector<f64> {
        &self.input_offset
    }
    pub fn output_offset(&self) -> &DVector<f64> {
        &self.output_offset
    }
    pub fn states(&self) -> usize {
        self.a.nrows()
    }
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }
    pub fn outputs(&self) -> usize {
        self.c.nrows()
    }

    /// Markov parameter h(k): D for k = 0, C A^(k−1) B for k ≥ 1 (the impulse response, which is
    /// invariant under a change of state coordinates).
    pub fn markov(&self, k: usize) -> DMatrix<f64> {
        if k == 0 {
            return self.d.clone();
        }
        let mut cak = self.c.clone();
        for _ in 1..k {
            cak = &cak * &self.a;
        }
        cak * &self.b
    }

    /// Steady-state gain D + C (I − A)⁻¹ B, `None` if A has an eigenvalue at 1.
    pub fn dc_gain(&self) -> Option<DMatrix<f64>> {
        let n = self.states();
        let ia = DMatrix::identity(n, n) - &self.a;
        let x = ia.lu().solve(&self.b)?;
        Some(&self.d + &self.c * x)
    }

    /// Eigenvalues of A (the model's poles).
    pub fn eigenvalues(&self) -> Result<Vec<Complex<f64>>, ModelError> {
        eigenvalues(&self.a)
    }

    /// Largest eigenvalue modulus of A; < 1 means asymptotically stable.
    pub fn spectral_radius(&self) -> Result<f64, ModelError> {
        spectral_radius(&self.a)
    }

    /// Output for inputs `u` (inputs × samples, absolute units) from initial state `x0`.
    pub fn simulate(
        &self,
        u: &DMatrix<f64>,
        x0: &DVector<f64>,
    ) -> Result<DMatrix<f64>, ModelError> {
        if u.nrows() != self.inputs() {
            return Err(ModelError::InputChannels {
                expected: self.inputs(),
                got: u.nrows(),
            });
        }
        check_shape("x0", x0, self.states(), 1)?;
        let mut x = x0.clone();
        let mut du = DVector::zeros(self.inputs());
        let mut y = DMatrix::zeros(self.outputs(), u.ncols());
        let mut next = DVector::zeros(self.states());
        for k in 0..u.ncols() {
            du.copy_from(&u.column(k));
            du -= &self.input_offset;
            let mut yk = y.column_mut(k);
            yk.copy_from(&self.output_offset);
            yk.gemv(1.0, &self.c, &x, 1.0);
            yk.gemv(1.0, &self.d, &du, 1.0);
            next.gemv(1.0, &self.a, &x, 0.0);
            next.gemv(1.0, &self.b, &du, 1.0);
            std::mem::swap(&mut x, &mut next);
        }
        Ok(y)
    }
}

/// Eigenvalues of a square matrix by the real Schur form.
pub fn eigenvalues(a: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, ModelError> {
    if a.nrows() == 0 {
        return Ok(Vec::new());
    }
    let schur =
        Schur::try_new(a.clone(), 1e-14, 10_000).ok_or(ModelError::EigenvaluesDidNotConverge)?;
    Ok(schur.complex_eigenvalues().iter().copied().collect())
}

/// Largest eigenvalue modulus of a square matrix.
pub fn spectral_radius(a: &DMatrix<f64>) -> Result<f64, ModelError> {
    Ok(eigenvalues(a)?.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

fn check_shape<C: nalgebra::Dim, S: nalgebra::Storage<f64, nalgebra::Dyn, C>>(
    matrix: &'static str,
    m: &nalgebra::Matrix<f64, nalgebra::Dyn, C, S>,
    expected_rows: usize,
    expected_cols: usize,
) -> Result<(), ModelError> {
    if m.nrows() != expected_rows || m.ncols() != expected_cols {
        return Err(ModelError::Shape {
            matrix,
            expected_rows,
            expected_cols,
            rows: m.nrows(),
            cols: m.ncols(),
        });
    }
    Ok(())
}

fn check_finite<C: nalgebra::Dim, S: nalgebra::Storage<f64, nalgebra::Dyn, C>>(
    matrix: &'static str,
    m: &nalgebra::Matrix<f64, nalgebra::Dyn, C, S>,
) -> Result<(), ModelError> {
    for col in 0..m.ncols() {
        for row in 0..m.nrows() {
            let value = m[(row, col)];
            if !value.is_finite() {
                return Err(ModelError::NonFinite {
                    matrix,
                    row,
                    col,
                    value,
                });
            }
        }
    }
    Ok(())
}
