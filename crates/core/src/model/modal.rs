//! The modal form of a CD state-space model: with the SVD Gr = U Σ Vᵀ, the mode coordinates
//! ũ = Vᵀ u and ỹ = Uᵀ y decouple a spatially separable plant (thesis Eq. 4.1/5.1) into one SISO
//! system per spatial mode, so A is block-diagonal. Designs (observer gains, parity relations)
//! work mode by mode on this form: at 300 zones a full 1500-output model has no searchable gain,
//! but r small SISO blocks do. [`ModalModel::to_full`] assembles the equivalent full model:
//! A = blkdiag(A_k), B = [B_k v_kᵀ]_k (stacked), C = [u_k C_k]_k, D = Σ_k u_k D_k v_kᵀ.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use super::state_space::{ModelError, StateSpaceModel};
use crate::control::ControlModel;
use crate::control::observer::{ModeModel, ObserverModel};

/// Which spatial modes to keep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ModeSelection {
    /// The `n` strongest.
    Count(usize),
    /// Every mode with σ_k ≥ ratio · σ_1.
    RelativeGain(f64),
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModalError {
    #[error("gain matrix has a non-finite entry")]
    NonFinite,
    #[error("no spatial mode passes the selection (largest gain {largest})")]
    NoModes { largest: f64 },
    #[error("the SVD of the gain matrix did not converge")]
    Svd,
    #[error("modal.{which}: {rows}×{cols} where {expected_rows}×{expected_cols} was expected")]
    Shape {
        which: &'static str,
        rows: usize,
        cols: usize,
        expected_rows: usize,
        expected_cols: usize,
    },
    #[error("modal.{which}: columns are not orthonormal (largest error {error:.2e})")]
    NotOrthonormal { which: &'static str, error: f64 },
    #[error("modal.modes[{mode}]: must have one input and one output")]
    NotSiso { mode: usize },
    #[error("modal.modes[{mode}]: unstable, spectral radius {radius} ≥ 1")]
    Unstable { mode: usize, radius: f64 },
    #[error("modal.modes[{mode}]: {source}")]
    Mode { mode: usize, source: ModelError },
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// Orthonormal output modes U (lanes × r), input modes V (zones × r) and their gains σ_k.
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialBasis {
    pub output_modes: DMatrix<f64>,
    pub input_modes: DMatrix<f64>,
    pub gains: Vec<f64>,
}

/// The spatial modes of a gain matrix (lanes × zones), strongest first.
pub fn gain_modes(gain: &DMatrix<f64>, select: ModeSelection) -> Result<SpatialBasis, ModalError> {
    if gain.iter().any(|v| !v.is_finite()) {
        return Err(ModalError::NonFinite);
    }
    let svd = gain
        .clone()
        .try_svd(true, true, 1e-14, 10_000)
        .ok_or(ModalError::Svd)?;
    let mut idx: Vec<usize> = (0..svd.singular_values.len()).collect();
    idx.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let largest = idx.first().map(|&k| svd.singular_values[k]).unwrap_or(0.0);
    let keep: Vec<usize> = match select {
        ModeSelection::Count(n) => idx.into_iter().take(n).collect(),
        ModeSelection::RelativeGain(r) => idx
            .into_iter()
            .filter(|&k| svd.singular_values[k] >= r * largest && largest > 0.0)
            .collect(),
    };
    if keep.is_empty() {
        return Err(ModalError::NoModes { largest });
    }
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(ModalError::Svd);
    };
    Ok(SpatialBasis {
        output_modes: DMatrix::from_fn(gain.nrows(), keep.len(), |m, k| u[(m, keep[k])]),
        input_modes: DMatrix::from_fn(gain.ncols(), keep.len(), |n, k| vt[(keep[k], n)]),
        gains: keep.iter().map(|&k| svd.singular_values[k]).collect(),
    })
}

/// A CD model in modal form, about its operating point. Validated on construction: shapes,
/// finite entries, orthonormal bases, SISO and stable modes.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalModel {
    basis: SpatialBasis,
    modes: Vec<StateSpaceModel>,
    input_offset: DVector<f64>,
    output_offset: DVector<f64>,
}

impl ModalModel {
    /// `modes[k]` maps ũ_k to ỹ_k about zero (its own offsets are folded into the full model's:
    /// ỹ_k's output offset adds u_k · y0_k to the lanes).
    pub fn new(
        basis: SpatialBasis,
        modes: Vec<StateSpaceModel>,
        input_offset: DVector<f64>,
        output_offset: DVector<f64>,
    ) -> Result<Self, ModalError> {
        let SpatialBasis {
            output_modes,
            input_modes,
            gains,
        } = &basis;
        let r = modes.len();
        let (lanes, zones) = (output_modes.nrows(), input_modes.nrows());
        let shape = |which, m: (usize, usize), e: (usize, usize)| {
            if m == e {
                Ok(())
            } else {
                Err(ModalError::Shape {
                    which,
                    rows: m.0,
                    cols: m.1,
                    expected_rows: e.0,
                    expected_cols: e.1,
                })
            }
        };
        shape("output_modes", output_modes.shape(), (lanes, r))?;
        shape("input_modes", input_modes.shape(), (zones, r))?;
        shape("gains", (gains.len(), 1), (r, 1))?;
        shape("input_offset", input_offset.shape(), (zones, 1))?;
        shape("output_offset", output_offset.shape(), (lanes, 1))?;
        let finite = output_modes.iter().chain(input_modes.iter()).chain(gains);
        if finite
            .chain(input_offset.iter())
            .chain(output_offset.iter())
            .any(|v| !v.is_finite())
        {
            return Err(ModalError::NonFinite);
        }
        orthonormal("output_modes", output_modes)?;
        orthonormal("input_modes", input_modes)?;
        for (mode, m) in modes.iter().enumerate() {
            if m.inputs() != 1 || m.outputs() != 1 {
                return Err(ModalError::NotSiso { mode });
            }
            let radius = m
                .spectral_radius()
                .map_err(|source| ModalError::Mode { mode, source })?;
            if radius >= 1.0 {
                return Err(ModalError::Unstable { mode, radius });
            }
        }
        Ok(Self {
            basis,
            modes,
            input_offset,
            output_offset,
        })
    }

    /// The realisation of the controllers' model y = z^-d g(z^-1) kp Gr u (thesis Eq. 5.1–5.2,
    /// Gr of Eq. 4.4) in this form, about zero: mode k is σ_k kp z^-d g(z^-1) with d + 1 states,
    /// a delay line of d samples followed by the pole of g(z^-1) = (1 − α)/(1 − α z^-1).
    pub fn realise(model: &ControlModel, select: ModeSelection) -> Result<Self, ModalError> {
        let basis = gain_modes(&model.gr(), select)?;
        let dynamics = model.dynamics();
        let modes = basis
            .gains
            .iter()
            .map(|&s| first_order_delay(model.kp * s, dynamics.alpha, dynamics.delay))
            .collect::<Result<Vec<_>, _>>()?;
        Self::new(
            basis,
            modes,
            DVector::zeros(model.zones),
            DVector::zeros(model.lanes),
        )
    }

    pub fn basis(&self) -> &SpatialBasis {
        &self.basis
    }
    pub fn output_modes(&self) -> &DMatrix<f64> {
        &self.basis.output_modes
    }
    pub fn input_modes(&self) -> &DMatrix<f64> {
        &self.basis.input_modes
    }
    /// σ_k of each mode's spatial gain (its temporal model carries the rest of the gain).
    pub fn gains(&self) -> &[f64] {
        &self.basis.gains
    }
    pub fn modes(&self) -> &[StateSpaceModel] {
        &self.modes
    }
    pub fn input_offset(&self) -> &DVector<f64> {
        &self.input_offset
    }
    pub fn output_offset(&self) -> &DVector<f64> {
        &self.output_offset
    }
    pub fn zones(&self) -> usize {
        self.basis.input_modes.nrows()
    }
    pub fn lanes(&self) -> usize {
        self.basis.output_modes.nrows()
    }
    pub fn states(&self) -> usize {
        self.modes.iter().map(StateSpaceModel::states).sum()
    }

    /// The same model as the observer-based controller takes it (`control::observer`): plain
    /// per-mode matrices, each mode reduced to its observable part, beside the bases and
    /// offsets.
    pub fn observer_model(&self) -> ObserverModel {
        ObserverModel {
            modes: self
                .modes
                .iter()
                .map(|m| {
                    ModeModel {
                        a: m.a().clone(),
                        b: m.b().clone(),
                        c: m.c().clone(),
                        d: m.d()[(0, 0)],
                    }
                    .observable_part()
                })
                .collect(),
            output_modes: self.basis.output_modes.clone(),
            input_modes: self.basis.input_modes.clone(),
            input_offset: self.input_offset.clone(),
            output_offset: self.output_offset.clone(),
        }
    }

    /// The largest spectral radius over the modes (that of the full, block-diagonal A).
    pub fn spectral_radius(&self) -> Result<f64, ModelError> {
        self.modes
            .iter()
            .map(|m| m.spectral_radius())
            .try_fold(0.0, |acc, r| r.map(|r| f64::max(acc, r)))
    }

    /// The equivalent full zones → lanes model (block-diagonal A).
    pub fn to_full(&self) -> Result<StateSpaceModel, ModelError> {
        let n = self.states();
        let (zones, lanes) = (self.zones(), self.lanes());
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, zones);
        let mut c = DMatrix::zeros(lanes, n);
        let mut d = DMatrix::zeros(lanes, zones);
        let mut y0 = self.output_offset.clone();
        let mut s = 0;
        for (k, mode) in self.modes.iter().enumerate() {
            let nk = mode.states();
            let uk = self.basis.output_modes.column(k);
            let vk = self.basis.input_modes.column(k);
            a.view_mut((s, s), (nk, nk)).copy_from(mode.a());
            b.view_mut((s, 0), (nk, zones))
                .copy_from(&(mode.b() * vk.transpose()));
            c.view_mut((0, s), (lanes, nk)).copy_from(&(uk * mode.c()));
            d += uk * mode.d() * vk.transpose();
            y0 += uk * mode.output_offset()[0];
            s += nk;
        }
        StateSpaceModel::new(a, b, c, d, self.input_offset.clone(), y0)
    }
}

fn orthonormal(which: &'static str, m: &DMatrix<f64>) -> Result<(), ModalError> {
    let gram = m.transpose() * m;
    let error = (gram - DMatrix::identity(m.ncols(), m.ncols())).amax();
    if error <= 1e-6 {
        Ok(())
    } else {
        Err(ModalError::NotOrthonormal { which, error })
    }
}

/// y(k) = α y(k−1) + (1 − α) gain · u(k − d), d ≥ 1: states s_1..s_d (the delay line, s_1 = u
/// one sample ago) and q (y one sample ago), so y(k) = α q(k) + (1 − α) gain · s_d(k).
fn first_order_delay(gain: f64, alpha: f64, delay: usize) -> Result<StateSpaceModel, ModelError> {
    let d = delay.max(1);
    let n = d + 1;
    let mut a = DMatrix::zeros(n, n);
    for i in 1..d {
        a[(i, i - 1)] = 1.0;
    }
    a[(d, d - 1)] = (1.0 - alpha) * gain;
    a[(d, d)] = alpha;
    let mut b = DMatrix::zeros(n, 1);
    b[(0, 0)] = 1.0;
    let mut c = DMatrix::zeros(1, n);
    c[(0, d - 1)] = (1.0 - alpha) * gain;
    c[(0, d)] = alpha;
    StateSpaceModel::new(
        a,
        b,
        c,
        DMatrix::zeros(1, 1),
        DVector::zeros(1),
        DVector::zeros(1),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> ControlModel {
        ControlModel {
            zones: 8,
            lanes: 40,
            kp: 0.15,
            sigma2: 4.0,
            lanes_per_zone: 5.0,
            centre_offset: 2.0,
            alpha: 0.6,
            delay: 2,
            zone_centres: None,
        }
    }

    #[test]
    fn realisation_of_eq_5_1_has_the_model_s_impulse_response() {
        let m = small();
        let modal = ModalModel::realise(&m, ModeSelection::Count(m.zones)).unwrap();
        assert_eq!(modal.states(), m.zones * (m.delay + 1));
        let full = modal.to_full().unwrap();
        let kgr = m.gr() * m.kp;
        // h(j) = 0 before the delay, kp Gr (1 − α) α^(j − d) from it.
        for j in 0..m.delay {
            assert!(full.markov(j).amax() < 1e-12, "h({j}) must be zero");
        }
        for j in m.delay..m.delay + 4 {
            let want = &kgr * ((1.0 - m.alpha) * m.alpha.powi((j - m.delay) as i32));
            let err = (full.markov(j) - want).amax();
            assert!(err < 1e-9, "h({j}) off by {err}");
        }
        let dc = full.dc_gain().unwrap();
        assert!((dc - &kgr).amax() < 1e-9, "steady state is kp·Gr");
        assert!((modal.spectral_radius().unwrap() - m.alpha).abs() < 1e-12);
    }

    #[test]
    fn fewer_modes_keep_the_strongest_part_of_the_gain() {
        let m = small();
        let all = ModalModel::realise(&m, ModeSelection::Count(m.zones)).unwrap();
        let few = ModalModel::realise(&m, ModeSelection::Count(3)).unwrap();
        assert_eq!(few.modes().len(), 3);
        assert_eq!(few.gains(), &all.gains()[..3]);
        assert!(few.gains().windows(2).all(|w| w[0] >= w[1]));
    }

    #[test]
    fn construction_refuses_bad_bases_and_unstable_modes() {
        let m = small();
        let ok = ModalModel::realise(&m, ModeSelection::Count(2)).unwrap();
        let rebuild = |out: DMatrix<f64>, modes: Vec<StateSpaceModel>| {
            ModalModel::new(
                SpatialBasis {
                    output_modes: out,
                    ..ok.basis().clone()
                },
                modes,
                ok.input_offset().clone(),
                ok.output_offset().clone(),
            )
        };
        let scaled = ok.output_modes() * 2.0;
        assert!(matches!(
            rebuild(scaled, ok.modes().to_vec()),
            Err(ModalError::NotOrthonormal {
                which: "output_modes",
                ..
            })
        ));
        let unstable = first_order_delay(1.0, 1.0, 1).unwrap();
        assert!(matches!(
            rebuild(
                ok.output_modes().clone(),
                vec![ok.modes()[0].clone(), unstable]
            ),
            Err(ModalError::Unstable { mode: 1, .. })
        ));
        assert!(matches!(
            rebuild(ok.output_modes().clone(), vec![ok.modes()[0].clone()]),
            Err(ModalError::Shape {
                which: "output_modes",
                ..
            })
        ));
        assert!(matches!(
            gain_modes(
                &DMatrix::from_element(3, 2, f64::NAN),
                ModeSelection::Count(1)
            ),
            Err(ModalError::NonFinite)
        ));
    }
}
