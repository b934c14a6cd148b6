//! The observer file (`filmcd design observer --out …`, loaded by the runtime from
//! `[control.observer] design_file`): the designed gain K_k of every spatial mode, the eigenvalue
//! region it was assigned in, β of G_c (Eq. 5.33), and a reference to the model it was designed
//! for. Versioned; a file is outside data, so everything is checked again on loading — against
//! the line's model (the reference must be the line's own, key by key) and against the modes
//! realised from it (one gain per mode of the right length, every observer A_k − K_k C_k
//! stable) — and an error names the key.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::ObserverModel;
use super::design::{DesignSettings, ModalGainDesign};
use super::gain::EigenRegion;
use crate::control::ControlModel;

/// The format this build writes and reads.
pub const OBSERVER_FILE_VERSION: u32 = 1;

/// Serde form of an observer design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObserverFile {
    pub version: u32,
    pub model: ModelReference,
    pub design: DesignRecord,
    /// One per spatial mode, strongest first (the order the model's realisation gives).
    pub modes: Vec<ModeGain>,
}

/// `[model]`: the controllers' model (thesis Eq. 5.1–5.2) the gains were designed for. The
/// runtime refuses the file unless every key equals its own model's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelReference {
    /// The model file (or runtime config) the design was made from, as given to the design
    /// command; for the reader, not checked.
    pub source: String,
    pub zones: usize,
    pub lanes: usize,
    pub kp: f64,
    pub sigma2: f64,
    pub lanes_per_zone: f64,
    pub centre_offset: f64,
    pub alpha: f64,
    pub delay: usize,
    /// The zone → lane table, where the model has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zone_centres: Option<Vec<f64>>,
    /// Spatial modes realised (one gain each).
    pub spatial_modes: usize,
}

/// `[design]`: how the gains were found, and the controller's β.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignRecord {
    /// β of the dynamic compensator G_c (Eq. 5.33), 0 ≤ β < 1.
    pub beta: f64,
    /// The region every eigenvalue of A_k − K_k C_k was assigned in (Eq. 5.24), −1 < lo < hi < 1.
    pub region_lo: f64,
    pub region_hi: f64,
    /// Seed of the genetic search (mode k used seed + k).
    pub seed: u64,
    /// J₁ (Eq. 5.15) and J₂ (Eq. 5.16) of the whole observer, and those of the steady-state
    /// Kalman gain (Q = I, R = 1) on the same model, the baseline the design has to beat.
    pub j1: f64,
    pub j2: f64,
    pub kalman_j1: f64,
    pub kalman_j2: f64,
}

/// `[[modes]]`: one spatial mode's gain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeGain {
    /// K_k, one entry per state of the mode's observable realisation.
    pub gain: Vec<f64>,
    /// The eigenvalues of A_k − K_k C_k it was assigned.
    pub eigenvalues: Vec<f64>,
    pub j1: f64,
    pub j2: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObserverFileError {
    #[error("version: {got} is not a version this build reads ({OBSERVER_FILE_VERSION})")]
    Version { got: u32 },
    #[error("{key}: {reason}")]
    Invalid { key: String, reason: String },
}

fn invalid(key: impl Into<String>, reason: impl Into<String>) -> ObserverFileError {
    ObserverFileError::Invalid {
        key: key.into(),
        reason: reason.into(),
    }
}

impl ModelReference {
    pub fn of(model: &ControlModel, source: &str, spatial_modes: usize) -> Self {
        Self {
            source: source.to_owned(),
            zones: model.zones,
            lanes: model.lanes,
            kp: model.kp,
            sigma2: model.sigma2,
            lanes_per_zone: model.lanes_per_zone,
            centre_offset: model.centre_offset,
            alpha: model.alpha,
            delay: model.delay,
            zone_centres: model.zone_centres.clone(),
            spatial_modes,
        }
    }

    /// The first key whose value differs from `model`'s, with both values.
    fn differs_from(&self, model: &ControlModel) -> Option<(&'static str, String, String)> {
        let num =
            |k: &'static str, a: f64, b: f64| (a != b).then(|| (k, a.to_string(), b.to_string()));
        let int = |k: &'static str, a: usize, b: usize| {
            (a != b).then(|| (k, a.to_string(), b.to_string()))
        };
        int("zones", self.zones, model.zones)
            .or_else(|| int("lanes", self.lanes, model.lanes))
            .or_else(|| num("kp", self.kp, model.kp))
            .or_else(|| num("sigma2", self.sigma2, model.sigma2))
            .or_else(|| num("lanes_per_zone", self.lanes_per_zone, model.lanes_per_zone))
            .or_else(|| num("centre_offset", self.centre_offset, model.centre_offset))
            .or_else(|| num("alpha", self.alpha, model.alpha))
            .or_else(|| int("delay", self.delay, model.delay))
            .or_else(|| {
                (self.zone_centres != model.zone_centres).then(|| {
                    let show = |c: &Option<Vec<f64>>| match c {
                        Some(c) => format!("a table of {} centres", c.len()),
                        None => "none".to_owned(),
                    };
                    (
                        "zone_centres",
                        show(&self.zone_centres),
                        show(&model.zone_centres),
                    )
                })
            })
    }
}

impl ObserverFile {
    /// The file of a design made on `model` (realised with `design.modes.len()` spatial modes).
    pub fn new(
        model: &ControlModel,
        source: &str,
        design: &ModalGainDesign,
        kalman: &ModalGainDesign,
        settings: &DesignSettings,
        beta: f64,
    ) -> Self {
        Self {
            version: OBSERVER_FILE_VERSION,
            model: ModelReference::of(model, source, design.modes.len()),
            design: DesignRecord {
                beta,
                region_lo: settings.region.lo,
                region_hi: settings.region.hi,
                seed: settings.ga.seed,
                j1: design.j1(),
                j2: design.j2(),
                kalman_j1: kalman.j1(),
                kalman_j2: kalman.j2(),
            },
            modes: design
                .modes
                .iter()
                .map(|d| ModeGain {
                    gain: d.gain.iter().copied().collect(),
                    eigenvalues: d.eigenvalues.clone(),
                    j1: d.j1,
                    j2: d.j2,
                })
                .collect(),
        }
    }

    /// β of G_c, once [`ObserverFile::check`] has accepted the file.
    pub fn beta(&self) -> f64 {
        self.design.beta
    }

    /// What can be checked without realising the model: the version, the model reference
    /// against the line's model, β, the region, and every number finite.
    pub fn check(&self, line: &ControlModel) -> Result<(), ObserverFileError> {
        if self.version != OBSERVER_FILE_VERSION {
            return Err(ObserverFileError::Version { got: self.version });
        }
        if let Some((key, file, ours)) = self.model.differs_from(line) {
            return Err(invalid(
                format!("model.{key}"),
                format!(
                    "the gains were designed for {file}, but the line's model has {ours}: \
                     design again for this model (`filmcd design observer`)"
                ),
            ));
        }
        let d = &self.design;
        if !(d.beta.is_finite() && (0.0..1.0).contains(&d.beta)) {
            return Err(invalid(
                "design.beta",
                format!("must be in [0, 1), got {}", d.beta),
            ));
        }
        let Some(region) = EigenRegion::new(d.region_lo, d.region_hi) else {
            return Err(invalid(
                "design.region_lo",
                format!(
                    "the region must satisfy −1 < region_lo < region_hi < 1, got {} .. {}",
                    d.region_lo, d.region_hi
                ),
            ));
        };
        if self.modes.len() != self.model.spatial_modes {
            return Err(invalid(
                "modes",
                format!(
                    "{} gains for model.spatial_modes = {}",
                    self.modes.len(),
                    self.model.spatial_modes
                ),
            ));
        }
        for (k, m) in self.modes.iter().enumerate() {
            if m.gain.iter().any(|v| !v.is_finite()) {
                return Err(invalid(format!("modes[{k}].gain"), "not finite"));
            }
            if let Some(l) = m
                .eigenvalues
                .iter()
                .find(|l| !(region.lo..=region.hi).contains(*l))
            {
                return Err(invalid(
                    format!("modes[{k}].eigenvalues"),
                    format!("{l} lies outside the region {} .. {}", region.lo, region.hi),
                ));
            }
        }
        Ok(())
    }

    /// The gains for the modes realised from the line's model: one per mode, each as long as
    /// its mode has states, and each observer stable (spectral radius of A_k − K_k C_k below
    /// 1). Call [`ObserverFile::check`] first.
    pub fn gains(&self, om: &ObserverModel) -> Result<Vec<DMatrix<f64>>, ObserverFileError> {
        if self.modes.len() != om.modes.len() {
            return Err(invalid(
                "modes",
                format!(
                    "{} gains, but the line's model realises {} spatial modes",
                    self.modes.len(),
                    om.modes.len()
                ),
            ));
        }
        let mut out = Vec::with_capacity(om.modes.len());
        for (k, (m, mode)) in self.modes.iter().zip(&om.modes).enumerate() {
            let n = mode.a.nrows();
            if m.gain.len() != n {
                return Err(invalid(
                    format!("modes[{k}].gain"),
                    format!("has {} entries, but the mode has {n} states", m.gain.len()),
                ));
            }
            let gain = DMatrix::from_column_slice(n, 1, &m.gain);
            let radius = (&mode.a - &gain * &mode.c)
                .complex_eigenvalues()
                .iter()
                .fold(0.0f64, |r, e| r.max(e.norm()));
            if radius.is_nan() || radius >= 1.0 {
                return Err(invalid(
                    format!("modes[{k}].gain"),
                    format!("gives an unstable observer (spectral radius of A − KC {radius:.4})"),
                ));
            }
            out.push(gain);
        }
        Ok(out)
    }
}
