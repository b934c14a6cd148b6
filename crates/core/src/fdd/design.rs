//! A set of residual generators (thesis §6.4, Fig. 6.3) and the thesis' own design of it on
//! the full lane model: p searched by the genetic algorithm in the left null space of W.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use super::moi::{BoundRule, Bounds, TradeOff};
use super::parity::{FaultDistribution, Indices, ParityError, ParitySpace};
use crate::ident::hash::Fnv1a64;
use crate::model::{ModalModel, StateSpaceModel};
use crate::optim::{GaError, GaSettings, minimise};

/// The fault a generator is made sensitive to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The gauge (a sensor fault, Eq. 6.31).
    Gauge,
    /// The die bolt of zone `i`, 0-based (an actuator fault, Eq. 6.32–6.33).
    Bolt(usize),
}

impl Target {
    /// The gauge generator followed by one per bolt.
    pub fn all(zones: usize) -> Vec<Target> {
        std::iter::once(Target::Gauge)
            .chain((0..zones).map(Target::Bolt))
            .collect()
    }
}

/// The coordinates residuals are formed in.
#[derive(Debug, Clone, PartialEq)]
pub enum Coordinates {
    /// The lanes and zones themselves (the thesis' form).
    Lanes,
    /// Mode coordinates ỹ = Φᵀ(y − y₀) and ũ = Vᵀ(u − u₀) of a modal model: Φ (lanes × r) and
    /// V (zones × r) with orthonormal columns.
    Modal {
        output_modes: DMatrix<f64>,
        input_modes: DMatrix<f64>,
    },
}

/// Alarm limit of one generator: it exceeds when |r − centre| > limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Threshold {
    pub centre: f64,
    pub limit: f64,
}

/// One residual generator r(k) = pᵀY(k) − hᵀU(k), h = Hᵀp (Eq. 6.9), with ‖p‖ = 1.
#[derive(Debug, Clone, PartialEq)]
pub struct Generator {
    pub target: Target,
    /// p over the output coordinates, oldest sample first: entry t·outputs + j weighs output j
    /// at time k − s + t.
    pub p: Vec<f64>,
    /// Hᵀp over the input coordinates, in the same order.
    pub h: Vec<f64>,
    pub indices: Indices,
    pub bounds: Bounds,
    /// Δ reached (Eq. 6.28); ≤ 1 meets both bounds.
    pub delta: f64,
    pub threshold: Option<Threshold>,
}

/// A validated design: window, coordinates, offsets and generators.
#[derive(Debug, Clone, PartialEq)]
pub struct FddDesign {
    window: usize,
    lanes: usize,
    zones: usize,
    coordinates: Coordinates,
    output_offset: Vec<f64>,
    input_offset: Vec<f64>,
    generators: Vec<Generator>,
    model_hash: String,
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum DesignError {
    #[error(transparent)]
    Parity(#[from] ParityError),
    #[error(transparent)]
    Ga(#[from] GaError),
    #[error("fdd.targets: bolt {zone} does not exist, the model has {zones} zones")]
    NoSuchBolt { zone: usize, zones: usize },
    #[error("fdd.window: no window up to {limit} traverses has a parity space for this model")]
    NoWindow { limit: usize },
    #[error("{key}: {reason}")]
    Invalid { key: String, reason: String },
}

/// What a design takes beside the model.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DesignSettings {
    /// s; `None`: the shortest window with a parity space.
    pub window: Option<usize>,
    /// The search (§6.2.4); generator g runs with seed `ga.seed + g`.
    pub ga: GaSettings,
    pub bounds: BoundRule,
}

/// The longest window tried when none is given.
const MAX_WINDOW: usize = 64;

impl FddDesign {
    /// Checks the shapes: coordinates against lanes and zones, p and h lengths, finite values,
    /// bolts in range, thresholds with a positive limit.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        window: usize,
        lanes: usize,
        zones: usize,
        coordinates: Coordinates,
        output_offset: Vec<f64>,
        input_offset: Vec<f64>,
        generators: Vec<Generator>,
        model_hash: String,
    ) -> Result<Self, DesignError> {
        let bad = |key: String, reason: String| Err(DesignError::Invalid { key, reason });
        if window == 0 {
            return bad("window".into(), "must be at least 1".into());
        }
        if output_offset.len() != lanes || input_offset.len() != zones {
            return bad(
                "output_offset / input_offset".into(),
                format!("must have {lanes} lanes and {zones} zones"),
            );
        }
        let (outs, ins) = match &coordinates {
            Coordinates::Lanes => (lanes, zones),
            Coordinates::Modal {
                output_modes,
                input_modes,
            } => {
                let r = output_modes.ncols();
                if output_modes.nrows() != lanes || input_modes.shape() != (zones, r) {
                    return bad(
                        "output_modes / input_modes".into(),
                        format!("must be {lanes} × r and {zones} × r with the same r"),
                    );
                }
                (r, r)
            }
        };
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(&output_offset) || !finite(&input_offset) {
            return bad("output_offset / input_offset".into(), "not finite".into());
        }
        if let Coordinates::Modal {
            output_modes,
            input_modes,
        } = &coordinates
            && (!finite(output_modes.as_slice()) || !finite(input_modes.as_slice()))
        {
            return bad("output_modes / input_modes".into(), "not finite".into());
        }
        for (g, gen_) in generators.iter().enumerate() {
            check_generator(g, gen_, (outs, ins), window, zones)?;
        }
        Ok(Self {
            window,
            lanes,
            zones,
            coordinates,
            output_offset,
            input_offset,
            generators,
            model_hash,
        })
    }

    pub fn window(&self) -> usize {
        self.window
    }
    pub fn lanes(&self) -> usize {
        self.lanes
    }
    pub fn zones(&self) -> usize {
        self.zones
    }
    pub fn coordinates(&self) -> &Coordinates {
        &self.coordinates
    }
    pub fn output_offset(&self) -> &[f64] {
        &self.output_offset
    }
    pub fn input_offset(&self) -> &[f64] {
        &self.input_offset
    }
    pub fn generators(&self) -> &[Generator] {
        &self.generators
    }
    /// FNV-1a 64 of the model the design was made from (see [`model_hash`], [`modal_hash`]).
    pub fn model_hash(&self) -> &str {
        &self.model_hash
    }
    /// Output and input coordinates per sample (lanes and zones, or r and r).
    pub fn dims(&self) -> (usize, usize) {
        match &self.coordinates {
            Coordinates::Lanes => (self.lanes, self.zones),
            Coordinates::Modal { output_modes, .. } => (output_modes.ncols(), output_modes.ncols()),
        }
    }

    /// Sets every generator's threshold (one per generator, in order).
    pub fn set_thresholds(&mut self, thresholds: &[Threshold]) -> Result<(), DesignError> {
        if thresholds.len() != self.generators.len() {
            return Err(DesignError::Invalid {
                key: "thresholds".into(),
                reason: format!(
                    "need {} thresholds, got {}",
                    self.generators.len(),
                    thresholds.len()
                ),
            });
        }
        for (g, t) in thresholds.iter().enumerate() {
            if !(t.centre.is_finite() && t.limit.is_finite() && t.limit > 0.0) {
                return Err(DesignError::Invalid {
                    key: format!("generators[{g}].threshold"),
                    reason: "needs a finite centre and a positive limit".into(),
                });
            }
        }
        for (gen_, t) in self.generators.iter_mut().zip(thresholds) {
            gen_.threshold = Some(*t);
        }
        Ok(())
    }
}

/// One generator against its design's sizes: p and h lengths, finite entries, its bolt, its
/// threshold.
fn check_generator(
    g: usize,
    gen_: &Generator,
    (outs, ins): (usize, usize),
    window: usize,
    zones: usize,
) -> Result<(), DesignError> {
    let bad = |k: &str, reason: String| {
        Err(DesignError::Invalid {
            key: format!("generators[{g}].{k}"),
            reason,
        })
    };
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if gen_.p.len() != outs * (window + 1) {
        return bad("p", format!("must have {} entries", outs * (window + 1)));
    }
    if gen_.h.len() != ins * (window + 1) {
        return bad("h", format!("must have {} entries", ins * (window + 1)));
    }
    if !finite(&gen_.p) || !finite(&gen_.h) {
        return bad("p / h", "not finite".into());
    }
    if let Target::Bolt(i) = gen_.target
        && i >= zones
    {
        return bad("zone", format!("{i} is not below {zones} zones"));
    }
    if let Some(t) = gen_.threshold
        && !(t.centre.is_finite() && t.limit.is_finite() && t.limit > 0.0)
    {
        return bad(
            "threshold",
            "needs a finite centre and a positive limit".into(),
        );
    }
    Ok(())
}

/// Seed of generator `g`'s search: each generator its own reproducible stream.
pub(super) fn generator_seed(ga: &GaSettings, g: usize) -> u64 {
    ga.seed.wrapping_add(g as u64)
}

/// The thesis' design (§6.1–6.4) on the full model: for each target, p = N q / ‖q‖ with N the
/// left null space of W, q searched by the genetic algorithm to minimise Δ of Eq. 6.26.
/// Practical at the thesis' size (tens of outputs); see [`super::modal`] for full width.
pub fn design_lanes(
    model: &StateSpaceModel,
    targets: &[Target],
    settings: &DesignSettings,
) -> Result<FddDesign, DesignError> {
    let (space, basis) = match settings.window {
        Some(s) => {
            let space = ParitySpace::new(model, s)?;
            let basis = space.parity_basis()?;
            (space, basis)
        }
        None => shortest_window(model)?,
    };
    let z = space.z();
    let mut generators = Vec::with_capacity(targets.len());
    for (g, &target) in targets.iter().enumerate() {
        let fault = match target {
            Target::Gauge => FaultDistribution::sensor(model),
            Target::Bolt(i) if i < model.inputs() => FaultDistribution::actuator(model, i),
            Target::Bolt(zone) => {
                return Err(DesignError::NoSuchBolt {
                    zone,
                    zones: model.inputs(),
                });
            }
        };
        let m = space.m(&fault)?;
        let trade = TradeOff::new(&basis, &z, &m);
        let bounds = trade.bounds(settings.bounds);
        check_bounds(g, bounds)?;
        let ga = GaSettings {
            seed: generator_seed(&settings.ga, g),
            ..settings.ga
        };
        let found = minimise(trade.dim(), &ga, |q| bounds.delta(trade.indices(q)))?;
        let p = (&basis * DVector::from_vec(found.best)).normalize();
        let indices = Indices::of(&p, &z, &m);
        let h = space.h().transpose() * &p;
        generators.push(Generator {
            target,
            p: p.as_slice().to_vec(),
            h: h.as_slice().to_vec(),
            indices,
            bounds,
            delta: bounds.delta(indices),
            threshold: None,
        });
    }
    FddDesign::new(
        space.window(),
        model.outputs(),
        model.inputs(),
        Coordinates::Lanes,
        model.output_offset().as_slice().to_vec(),
        model.input_offset().as_slice().to_vec(),
        generators,
        model_hash(model),
    )
}

/// Refuses bounds a search cannot use (a designer's NaN, a zero or wrong-signed ε).
pub(super) fn check_bounds(g: usize, bounds: Bounds) -> Result<(), DesignError> {
    bounds.check().map_err(|reason| DesignError::Invalid {
        key: format!("generators[{g}].bounds"),
        reason,
    })
}

fn shortest_window(model: &StateSpaceModel) -> Result<(ParitySpace, DMatrix<f64>), DesignError> {
    for s in 1..=MAX_WINDOW {
        let space = ParitySpace::new(model, s)?;
        match space.parity_basis() {
            Ok(basis) => return Ok((space, basis)),
            Err(ParityError::NoParitySpace { .. }) => continue,
            Err(e) => return Err(e.into()),
        }
    }
    Err(DesignError::NoWindow { limit: MAX_WINDOW })
}

/// FNV-1a 64 of a full model: shapes, then A, B, C, D and the offsets (column-major f64 bytes).
pub fn model_hash(model: &StateSpaceModel) -> String {
    let mut h = Fnv1a64::default();
    for m in [model.a(), model.b(), model.c(), model.d()] {
        h.count(m.nrows());
        h.count(m.ncols());
        h.f64s(m.as_slice());
    }
    h.f64s(model.input_offset().as_slice());
    h.f64s(model.output_offset().as_slice());
    h.hex()
}

/// FNV-1a 64 of a modal model: the bases, gains, each mode's matrices and the offsets.
pub fn modal_hash(modal: &ModalModel) -> String {
    let mut h = Fnv1a64::default();
    for m in [modal.output_modes(), modal.input_modes()] {
        h.count(m.nrows());
        h.count(m.ncols());
        h.f64s(m.as_slice());
    }
    h.f64s(modal.gains());
    for mode in modal.modes() {
        for m in [mode.a(), mode.b(), mode.c(), mode.d()] {
            h.count(m.nrows());
            h.f64s(m.as_slice());
        }
        h.f64s(mode.output_offset().as_slice());
    }
    h.f64s(modal.input_offset().as_slice());
    h.f64s(modal.output_offset().as_slice());
    h.hex()
}
