//! Synthetic identification data with known answers, for tests, benches and dry runs:
//! random stable MIMO systems and the die response experiment y = z^-d g(z^-1) kp Gr u + e of
//! thesis Eq. 4.1/5.1–5.2 driven by per-zone PRBS (Appendix B.1 steps 1–3).

use nalgebra::{Complex, DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use thiserror::Error;

use super::data::{DataError, IoData};
use super::prbs::{Prbs, PrbsError, PrbsSpec};
use crate::model::state_space::StateSpaceModel;
use crate::response::{FirstOrderDelay, SpatialResponse};

/// Seeded Gaussian noise (Box–Muller), so experiments are reproducible bit for bit.
pub struct Noise {
    rng: ChaCha8Rng,
}

impl Noise {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
    /// Standard normal sample.
    pub fn normal(&mut self) -> f64 {
        let u1: f64 = self.rng.random::<f64>().max(f64::MIN_POSITIVE);
        let u2: f64 = self.rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    /// Uniform sample in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.rng.random::<f64>()
    }
}

/// A random stable, generically minimal system of order `n` with its true poles: real poles and
/// complex pairs with moduli in [0.3, 0.9], hidden by a random similarity transform.
pub fn random_stable_system(
    seed: u64,
    n: usize,
    inputs: usize,
    outputs: usize,
) -> (StateSpaceModel, Vec<Complex<f64>>) {
    let mut rng = Noise::new(seed);
    let mut a = DMatrix::zeros(n, n);
    let mut poles = Vec::with_capacity(n);
    let mut k = 0;
    while k < n {
        let r = rng.uniform(0.3, 0.9);
        if k + 1 < n && rng.uniform(0.0, 1.0) < 0.5 {
            let th = rng.uniform(0.2, 2.5);
            let (re, im) = (r * th.cos(), r * th.sin());
            a[(k, k)] = re;
            a[(k, k + 1)] = im;
            a[(k + 1, k)] = -im;
            a[(k + 1, k + 1)] = re;
            poles.push(Complex::new(re, im));
            poles.push(Complex::new(re, -im));
            k += 2;
        } else {
            let re = if rng.uniform(0.0, 1.0) < 0.5 { r } else { -r };
            a[(k, k)] = re;
            poles.push(Complex::new(re, 0.0));
            k += 1;
        }
    }
    // Well-conditioned similarity: identity plus a small random part.
    let t = DMatrix::from_fn(
        n,
        n,
        |i, j| if i == j { 1.0 } else { 0.0 } + 0.3 * rng.normal(),
    );
    let t_inv = t
        .clone()
        .try_inverse()
        .unwrap_or_else(|| DMatrix::identity(n, n));
    let a = &t * a * t_inv;
    let b = DMatrix::from_fn(n, inputs, |_, _| rng.normal());
    let c = DMatrix::from_fn(outputs, n, |_, _| rng.normal());
    let d = DMatrix::zeros(outputs, inputs);
    let model = StateSpaceModel::new(a, b, c, d, DVector::zeros(inputs), DVector::zeros(outputs))
        .unwrap_or_else(|_| unreachable!("shapes are constructed consistently"));
    (model, poles)
}

/// Drive `model` with independent seeded ±1 white inputs; add white output noise of std
/// `noise_std`. Returns (u, y) as inputs × samples, outputs × samples.
pub fn white_input_response(
    model: &StateSpaceModel,
    samples: usize,
    noise_std: f64,
    seed: u64,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut rng = Noise::new(seed);
    let u = DMatrix::from_fn(model.inputs(), samples, |_, _| {
        if rng.uniform(0.0, 1.0) < 0.5 {
            -1.0
        } else {
            1.0
        }
    });
    let mut y = model
        .simulate(&u, &DVector::zeros(model.states()))
        .unwrap_or_else(|_| unreachable!("u has the model's input count"));
    for v in y.iter_mut() {
        *v += noise_std * rng.normal();
    }
    (u, y)
}

/// Why a synthetic experiment could not be produced.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ExperimentError {
    #[error(transparent)]
    Prbs(#[from] PrbsError),
    #[error(transparent)]
    Data(#[from] DataError),
}

/// A PRBS experiment on the die response model.
#[derive(Debug, Clone)]
pub struct DieExperiment {
    pub spatial: SpatialResponse,
    pub dynamics: FirstOrderDelay,
    /// Process gain kp (thesis: 0.15 % per % of set-point).
    pub kp: f64,
    /// Zones (and lanes) dropped at each edge: excited zones and kept lanes are the inner ones.
    pub edge: usize,
    pub prbs: PrbsSpec,
    pub samples: usize,
    /// Std of white measurement noise on every lane, in % thickness.
    pub noise_std: f64,
    pub seed: u64,
}

impl DieExperiment {
    /// Excited zones × samples set-points and kept lanes × samples profiles. Edge zones stay at the
    /// middle of the PRBS range.
    pub fn run(&self) -> Result<IoData, ExperimentError> {
        let prbs = Prbs::new(self.prbs)?;
        let zones = self.spatial.zones;
        let active = zones.saturating_sub(2 * self.edge);
        let u_active = prbs.multichannel(active, self.samples)?;
        let mid = 0.5 * (self.prbs.low + self.prbs.high);
        let gr = self.spatial.gr();
        let mut noise = Noise::new(self.seed);
        let lanes = self.spatial.lanes;
        let kept = lanes.saturating_sub(2 * self.edge);
        let mut y = DMatrix::zeros(kept, self.samples);
        let mut state = DVector::zeros(lanes); // g(z^-1) applied lane-wise
        let alpha = self.dynamics.alpha;
        let mut u_full = DVector::zeros(zones);
        for k in 0..self.samples {
            // v(k) = kp Gr u(k − d), deviations from the operating point.
            u_full.fill(0.0);
            if k >= self.dynamics.delay {
                let kk = k - self.dynamics.delay;
                for z in 0..active {
                    u_full[z + self.edge] = u_active[(z, kk)] - mid;
                }
            }
            let v = &gr * &u_full * self.kp;
            state = &state * alpha + v * (1.0 - alpha);
            for j in 0..kept {
                y[(j, k)] = state[j + self.edge] + self.noise_std * noise.normal();
            }
        }
        Ok(IoData::new(u_active, y)?)
    }
}
