//! Shared pieces of the FDD tests: the thesis-size and shipped-size models, a simulated plant
//! (the model itself plus gauge noise and small state disturbances) and fault injection.
#![allow(dead_code)]

use filmcd_core::control::ControlModel;
use filmcd_core::fdd::FddDesign;
use filmcd_core::model::{ModalModel, ModeSelection, StateSpaceModel};
use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The thesis' FDD size (§6.3–6.4): 10 lanes and bolts with the edges removed, 8 × 8, one
/// lane per zone; Gr is mean-free, so 7 spatial modes carry all of it.
pub fn thesis_control_model() -> ControlModel {
    ControlModel {
        zones: 8,
        lanes: 8,
        kp: 1.0,
        sigma2: 0.6,
        lanes_per_zone: 1.0,
        centre_offset: 0.0,
        alpha: 0.7,
        delay: 1,
        zone_centres: None,
    }
}

/// The thesis-size model about an operating point: setpoints 50 %, thickness 100 % of target.
pub fn thesis_model() -> StateSpaceModel {
    let m = thesis_control_model();
    let full = ModalModel::realise(&m, ModeSelection::Count(7))
        .and_then(|modal| Ok(modal.to_full()?))
        .expect("thesis-size model");
    StateSpaceModel::new(
        full.a().clone(),
        full.b().clone(),
        full.c().clone(),
        full.d().clone(),
        DVector::from_element(m.zones, 50.0),
        DVector::from_element(m.lanes, 100.0),
    )
    .expect("operating point")
}

/// The shipped line (49 zones, 245 lanes) or a wider one at 5 lanes per zone.
pub fn line_modal(zones: usize) -> ModalModel {
    let m = ControlModel {
        zones,
        lanes: 5 * zones,
        ..ControlModel::thesis_49(0.8, 2)
    };
    ModalModel::realise(&m, ModeSelection::RelativeGain(1e-3)).expect("line model")
}

/// A fault to inject.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    None,
    /// `size` added to bolt `zone`'s input from traverse `from` (Eq. 6.33).
    Additive {
        zone: usize,
        size: f64,
        from: usize,
    },
    /// Bolt `zone` keeps the input it had at traverse `from`.
    Stuck {
        zone: usize,
        from: usize,
    },
    /// Every measurement scaled by `gain` from traverse `from` (§6.3's sensor fault).
    GaugeGain {
        gain: f64,
        from: usize,
    },
}

pub struct Run {
    pub y: Vec<Vec<f64>>,
    pub u: Vec<Vec<f64>>,
}

/// Traverses of the model as plant: commanded inputs a random walk around the operating point
/// (a controller's moves), gauge noise `noise` per lane, state disturbance `dist` per state.
pub fn simulate(
    model: &StateSpaceModel,
    traverses: usize,
    fault: Fault,
    noise: f64,
    dist: f64,
    seed: u64,
) -> Run {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = model.states();
    let mut x = DVector::zeros(n);
    let mut cmd = model.input_offset().clone();
    let mut held = cmd.clone();
    let (mut ys, mut us) = (Vec::new(), Vec::new());
    for k in 0..traverses {
        for v in cmd.iter_mut() {
            *v += 0.3 * gaussian(&mut rng);
        }
        // The commanded inputs wander but stay near the operating point.
        cmd = model.input_offset() + (&cmd - model.input_offset()) * 0.95;
        let mut applied = cmd.clone();
        match fault {
            Fault::Additive { zone, size, from } if k >= from => applied[zone] += size,
            Fault::Stuck { zone, from } if k >= from => applied[zone] = held[zone],
            _ => held.copy_from(&cmd),
        }
        let du = &applied - model.input_offset();
        let mut y = model.c() * &x + model.d() * &du + model.output_offset();
        if let Fault::GaugeGain { gain, from } = fault
            && k >= from
        {
            y *= gain;
        }
        for v in y.iter_mut() {
            *v += noise * gaussian(&mut rng);
        }
        let w = DVector::from_fn(n, |_, _| dist * gaussian(&mut rng));
        x = model.a() * &x + model.b() * &du + w;
        ys.push(y.as_slice().to_vec());
        us.push(cmd.as_slice().to_vec());
    }
    Run { y: ys, u: us }
}

/// Each generator's residuals over a run (once the window is full).
pub fn residual_series(design: &FddDesign, run: &Run) -> Vec<Vec<f64>> {
    let traverses = run
        .y
        .iter()
        .zip(&run.u)
        .map(|(y, u)| (y.as_slice(), u.as_slice()));
    filmcd_core::fdd::residual_series(design, traverses).expect("finite run")
}

pub fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
