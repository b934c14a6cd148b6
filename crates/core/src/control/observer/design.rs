//! The observer gain's design (thesis §5.2.1.2): a seeded genetic algorithm (`core::optim::ga`)
//! over the eigenstructure parameters Z (and W), minimising J₁ (the thesis finds J₁ and J₂ do
//! not conflict, so one index suffices). Every candidate is a stable observer by construction
//! (its eigenvalues lie in the regions); one whose λ hits an eigenvalue of A or whose V is
//! singular scores +∞.
//!
//! At the thesis' size (8 outputs, 14 states) the full design: Z (n) and W (p × n) searched
//! together. At the line's size the CD-structured model is block-diagonal per spatial mode, and
//! the design runs mode by mode: with the modes' output directions orthonormal, A − KC is
//! blkdiag(A_k − K_k C_k) for K = [K_k u_kᵀ]_k, so J₁ of the whole observer is the largest J₁
//! over the modes and J₂ the larger of 1 (the lanes' directions outside the modes) and the
//! modes' J₂. A mode has one output, where vᵢ scales with wᵢ and K does not depend on W: only Z
//! is searched.

use nalgebra::DMatrix;

use super::ObserverModel;
use super::gain::{EigenRegion, assign, j1, j2, kalman_gain};
use crate::optim::ga::{GaError, GaSettings, minimise_from};

/// Settings of a gain design.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignSettings {
    /// The region every eigenvalue of A − KC is assigned in.
    pub region: EigenRegion,
    pub ga: GaSettings,
}

impl Default for DesignSettings {
    fn default() -> Self {
        Self {
            region: EigenRegion { lo: -0.5, hi: 0.95 },
            ga: GaSettings {
                // z covers sin² over one half period.
                initial_range: std::f64::consts::FRAC_PI_2,
                ..GaSettings::default()
            },
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    #[error(transparent)]
    Ga(#[from] GaError),
    #[error("mode {mode}: no parameter set the search tried gives an observer gain")]
    NoGain { mode: usize },
}

/// One designed gain with its indices.
#[derive(Debug, Clone, PartialEq)]
pub struct GainDesign {
    /// K (states × outputs).
    pub gain: DMatrix<f64>,
    /// The assigned eigenvalues of A − KC.
    pub eigenvalues: Vec<f64>,
    pub j1: f64,
    pub j2: f64,
}

/// The gain of one model (A n × n, C p × n) by the full design of Eq. 5.21–5.27.
pub fn design_gain(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    settings: &DesignSettings,
    mode: usize,
) -> Result<GainDesign, DesignError> {
    let (n, p) = (a.nrows(), c.nrows());
    let free_w = p > 1;
    let dim = n + if free_w { p * n } else { 0 };
    let unpack = |x: &[f64]| {
        let lambdas: Vec<f64> = x[..n]
            .iter()
            .map(|&z| settings.region.eigenvalue(z))
            .collect();
        let w = if free_w {
            DMatrix::from_column_slice(p, n, &x[n..])
        } else {
            DMatrix::from_element(1, n, 1.0)
        };
        (lambdas, w)
    };
    let seeds: Vec<Vec<f64>> = kalman_parameters(a, c, &settings.region, free_w)
        .into_iter()
        .collect();
    let outcome = minimise_from(dim, &settings.ga, &seeds, |x| {
        let (lambdas, w) = unpack(x);
        match assign(a, c, &w, &lambdas) {
            Ok(k) => j1(a, c, &k),
            Err(_) => f64::INFINITY,
        }
    })?;
    let (eigenvalues, w) = unpack(&outcome.best);
    let gain = assign(a, c, &w, &eigenvalues).map_err(|_| DesignError::NoGain { mode })?;
    Ok(GainDesign {
        j1: j1(a, c, &gain),
        j2: j2(a, c, &gain),
        gain,
        eigenvalues,
    })
}

/// The steady-state Kalman gain (Q = I, R = I) as design parameters, where the family can
/// express it: real, distinct eigenvalues of A − KC inside the region. z = asin √((λ − lo)/(hi − lo)),
/// wᵢ = Kᵀvᵢ with vᵢ the eigenvectors of (A − KC)ᵀ. Seeding the search with it makes the design
/// no worse than the Kalman gain wherever the comparison is possible.
fn kalman_parameters(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    region: &EigenRegion,
    free_w: bool,
) -> Option<Vec<f64>> {
    let (n, p) = (a.nrows(), c.nrows());
    let k = kalman_gain(a, c, &DMatrix::identity(n, n), &DMatrix::identity(p, p))?;
    let ft = (a - &k * c).transpose();
    let eig = ft.complex_eigenvalues();
    let mut lambdas = Vec::with_capacity(n);
    for e in eig.iter() {
        if e.im.abs() > 1e-9 || !(region.lo < e.re && e.re < region.hi) {
            return None;
        }
        lambdas.push(e.re);
    }
    let mut x: Vec<f64> = lambdas
        .iter()
        .map(|l| ((l - region.lo) / (region.hi - region.lo)).sqrt().asin())
        .collect();
    if free_w {
        for &l in &lambdas {
            // vᵢ: the null vector of Fᵀ − λᵢI (its last right singular vector).
            let m = &ft - DMatrix::identity(n, n) * l;
            let svd = m.svd(false, true);
            let vt = svd.v_t?;
            let (i_min, _) = svd
                .singular_values
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))?;
            let v = vt.row(i_min).transpose();
            x.extend((k.transpose() * v).iter());
        }
    }
    Some(x)
}

/// The mode-by-mode design of a CD model: one gain per spatial mode, each seeded with the
/// settings' seed plus the mode's index.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalGainDesign {
    pub modes: Vec<GainDesign>,
}

impl ModalGainDesign {
    /// J₁ of the whole observer: the largest over the modes.
    pub fn j1(&self) -> f64 {
        self.modes.iter().fold(0.0, |m, d| m.max(d.j1))
    }
    /// J₂ of the whole observer: 1 outside the modes' span, the modes' own inside it.
    pub fn j2(&self) -> f64 {
        self.modes.iter().fold(1.0, |m, d| m.max(d.j2))
    }
}

pub fn design_modal(
    model: &ObserverModel,
    settings: &DesignSettings,
) -> Result<ModalGainDesign, DesignError> {
    let modes = model
        .modes
        .iter()
        .enumerate()
        .map(|(k, m)| {
            let s = DesignSettings {
                ga: GaSettings {
                    seed: settings.ga.seed.wrapping_add(k as u64),
                    ..settings.ga
                },
                ..*settings
            };
            design_gain(&m.a, &m.c, &s, k)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(ModalGainDesign { modes })
}

/// The steady-state Kalman predictor gain of every mode for unit process and measurement
/// noise (Q = I, R = 1), with its J₁ and J₂: the baseline a design has to beat.
pub fn kalman_modal(model: &ObserverModel) -> Option<ModalGainDesign> {
    let modes = model
        .modes
        .iter()
        .map(|m| {
            let n = m.a.nrows();
            let gain = kalman_gain(
                &m.a,
                &m.c,
                &DMatrix::identity(n, n),
                &DMatrix::identity(1, 1),
            )?;
            Some(GainDesign {
                j1: j1(&m.a, &m.c, &gain),
                j2: j2(&m.a, &m.c, &gain),
                eigenvalues: Vec::new(),
                gain,
            })
        })
        .collect::<Option<Vec<_>>>()?;
    Some(ModalGainDesign { modes })
}
