//! The residual evaluation per traverse: every generator's r(k) = pᵀY(k) − hᵀU(k) (Eq. 6.9)
//! over the last s + 1 valid traverses, its threshold test, and the isolated fault.
//!
//! Built once from a design with every buffer sized; [`FddMonitor::step`] then allocates
//! nothing. Deterministic: the same traverses give bit-identical residuals.

use thiserror::Error;

use super::design::{Coordinates, FddDesign, Target, Threshold};

#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum MonitorError {
    #[error("fdd monitor: {input} has {got} entries, the design has {expected}")]
    Length {
        input: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("fdd monitor: {input}[{index}] is not finite")]
    NonFinite { input: &'static str, index: usize },
}

/// One generator's result for the latest traverse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeneratorResidual {
    pub target: Target,
    /// r(k) of Eq. 6.9.
    pub value: f64,
    pub threshold: Option<Threshold>,
    /// |r − centre| / limit; 0 without a threshold.
    pub ratio: f64,
    pub exceeds: bool,
}

/// Every generator's result, and the fault they point to.
#[derive(Debug, Clone, PartialEq)]
pub struct Residuals {
    /// False until s + 1 traverses have been seen since construction or [`FddMonitor::reset`];
    /// values are then 0 and nothing exceeds.
    pub ready: bool,
    pub generators: Vec<GeneratorResidual>,
    /// The target of the exceeding generator with the largest ratio (§6.4: the violated
    /// threshold names the fault), `None` if none exceeds.
    pub isolated: Option<Target>,
    /// Traverses taken since construction or reset.
    pub traverses: u64,
}

/// The runtime side of a design.
#[derive(Debug, Clone)]
pub struct FddMonitor {
    samples: usize,
    outs: usize,
    ins: usize,
    /// Φ and V column-major (lanes × r, zones × r) in modal coordinates.
    bases: Option<(Vec<f64>, Vec<f64>)>,
    y0: Vec<f64>,
    u0: Vec<f64>,
    p: Vec<f64>,
    h: Vec<f64>,
    y_ring: Vec<f64>,
    u_ring: Vec<f64>,
    head: usize,
    residuals: Residuals,
}

impl FddMonitor {
    pub fn new(design: &FddDesign) -> Self {
        let (outs, ins) = design.dims();
        let samples = design.window() + 1;
        let bases = match design.coordinates() {
            Coordinates::Lanes => None,
            Coordinates::Modal {
                output_modes,
                input_modes,
            } => Some((
                output_modes.as_slice().to_vec(),
                input_modes.as_slice().to_vec(),
            )),
        };
        let gens = design.generators();
        Self {
            samples,
            outs,
            ins,
            bases,
            y0: design.output_offset().to_vec(),
            u0: design.input_offset().to_vec(),
            p: gens.iter().flat_map(|g| g.p.iter().copied()).collect(),
            h: gens.iter().flat_map(|g| g.h.iter().copied()).collect(),
            y_ring: vec![0.0; samples * outs],
            u_ring: vec![0.0; samples * ins],
            head: samples - 1,
            residuals: Residuals {
                ready: false,
                generators: gens
                    .iter()
                    .map(|g| GeneratorResidual {
                        target: g.target,
                        value: 0.0,
                        threshold: g.threshold,
                        ratio: 0.0,
                        exceeds: false,
                    })
                    .collect(),
                isolated: None,
                traverses: 0,
            },
        }
    }

    /// Forgets the window (after a change of operating point or controller): residuals are
    /// not ready again until s + 1 new traverses.
    pub fn reset(&mut self) {
        self.y_ring.iter_mut().for_each(|v| *v = 0.0);
        self.u_ring.iter_mut().for_each(|v| *v = 0.0);
        self.head = self.samples - 1;
        self.residuals.ready = false;
        self.residuals.traverses = 0;
        self.residuals.isolated = None;
        for g in &mut self.residuals.generators {
            g.value = 0.0;
            g.ratio = 0.0;
            g.exceeds = false;
        }
    }

    pub fn residuals(&self) -> &Residuals {
        &self.residuals
    }

    /// Takes one new valid traverse: the lane profile `y_lanes` and the setpoints `u_zones`
    /// that were applied with it (the same units as the model's). A refused input leaves the
    /// window unchanged.
    pub fn step(&mut self, y_lanes: &[f64], u_zones: &[f64]) -> Result<&Residuals, MonitorError> {
        check("y_lanes", y_lanes, self.y0.len())?;
        check("u_zones", u_zones, self.u0.len())?;
        self.head = (self.head + 1) % self.samples;
        let (outs, ins, head) = (self.outs, self.ins, self.head);
        let y = &mut self.y_ring[head * outs..(head + 1) * outs];
        let u = &mut self.u_ring[head * ins..(head + 1) * ins];
        match &self.bases {
            None => {
                for (d, (v, o)) in y.iter_mut().zip(y_lanes.iter().zip(&self.y0)) {
                    *d = v - o;
                }
                for (d, (v, o)) in u.iter_mut().zip(u_zones.iter().zip(&self.u0)) {
                    *d = v - o;
                }
            }
            Some((phi, v_modes)) => {
                project(phi, y_lanes, &self.y0, y);
                project(v_modes, u_zones, &self.u0, u);
            }
        }
        self.residuals.traverses += 1;
        if self.residuals.traverses < self.samples as u64 {
            return Ok(&self.residuals);
        }
        self.residuals.ready = true;
        self.evaluate();
        Ok(&self.residuals)
    }

    fn evaluate(&mut self) {
        let (s1, outs, ins) = (self.samples, self.outs, self.ins);
        let mut best: Option<(f64, Target)> = None;
        for (g, out) in self.residuals.generators.iter_mut().enumerate() {
            let p = &self.p[g * outs * s1..(g + 1) * outs * s1];
            let h = &self.h[g * ins * s1..(g + 1) * ins * s1];
            let mut r = 0.0;
            for t in 0..s1 {
                // Time k − s + t sits in the slot after the newest, t further on.
                let slot = (self.head + 1 + t) % s1;
                r += dot(
                    &p[t * outs..(t + 1) * outs],
                    &self.y_ring[slot * outs..(slot + 1) * outs],
                );
                r -= dot(
                    &h[t * ins..(t + 1) * ins],
                    &self.u_ring[slot * ins..(slot + 1) * ins],
                );
            }
            out.value = r;
            (out.ratio, out.exceeds) = match out.threshold {
                Some(th) => {
                    let ratio = (r - th.centre).abs() / th.limit;
                    (ratio, ratio > 1.0)
                }
                None => (0.0, false),
            };
            if out.exceeds && best.is_none_or(|(b, _)| out.ratio > b) {
                best = Some((out.ratio, out.target));
            }
        }
        self.residuals.isolated = best.map(|(_, t)| t);
    }
}

fn check(input: &'static str, v: &[f64], expected: usize) -> Result<(), MonitorError> {
    if v.len() != expected {
        return Err(MonitorError::Length {
            input,
            expected,
            got: v.len(),
        });
    }
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(MonitorError::NonFinite { input, index }),
        None => Ok(()),
    }
}

/// out_k = Σ_j basis[j, k] (v_j − o_j), basis column-major.
fn project(basis: &[f64], v: &[f64], offset: &[f64], out: &mut [f64]) {
    let rows = v.len();
    for (k, o) in out.iter_mut().enumerate() {
        let col = &basis[k * rows..(k + 1) * rows];
        *o = col
            .iter()
            .zip(v.iter().zip(offset))
            .map(|(b, (x, x0))| b * (x - x0))
            .sum();
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
