//! Zone-map alignment: is each bolt's response on the film where the controllers' model puts
//! it? A map off by δ lanes leaves, after every move, a residual shaped like the derivative of
//! the responses — antisymmetric about each zone's centre. This estimates δ on line from the
//! moves the loop makes anyway.
//!
//! Per traverse, on first differences (the CD disturbance cancels, as in the fault monitor):
//! the model's filtered input x(k) = α x(k−1) + (1 − α) u(k−d) (Eq. 5.1–5.2), the model's
//! profile change kp·Gr·Δx, and the sensitivity of that change to a common shift δ of every
//! zone centre, φ = kp·Dr·Δx with D = ∂G/∂δ (column n: g·(m − cₙ)/σ², Eq. 4.2 differentiated)
//! and Dr its column means removed (Eq. 4.4). The residual e = Δy − kp·Gr·Δx ≈ δ·φ gives the
//! least-squares estimate δ̂ = Σ λʲ⟨e, φ⟩ / Σ λʲ⟨φ, φ⟩ with exponential forgetting λ, and its
//! standard error from what the fit leaves along φ traverse by traverse (a sandwich estimate:
//! the residual across the lanes is far from white). The first-order expansion holds
//! for δ small against the response width σ; a larger shift reads smaller than it is, with
//! its sign. Allocation-free after construction; deterministic.

/// The parts of the controllers' model (Eq. 4.2, 5.1–5.2) the estimate runs on: the caller
/// takes them from its `ControlModel`, so this module stays below the controllers.
#[derive(Debug, Clone, Copy)]
pub struct AlignmentModel<'a> {
    pub lanes: usize,
    /// One centre lane (0-based, fractional) per zone.
    pub zone_centres: &'a [f64],
    pub kp: f64,
    pub sigma2: f64,
    pub alpha: f64,
    pub delay: usize,
}

/// When the estimate counts as a misaligned map (`[fdd] misalignment_*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignmentLimits {
    /// Smallest |δ̂| that is an alarm, lanes.
    pub max_shift_lanes: f64,
    /// |δ̂| must also exceed this many standard errors (the moves were informative enough).
    pub min_z: f64,
    /// Forgetting factor λ per traverse (memory about 1 / (1 − λ) traverses).
    pub forgetting: f64,
}

/// The latest estimate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Alignment {
    /// δ̂, lanes: positive when the bolts act further to the right (higher lanes) than the
    /// model says. NaN before the first informative traverse.
    pub shift_lanes: f64,
    /// Its standard error, lanes (NaN before).
    pub std_error_lanes: f64,
    /// Both limits exceeded.
    pub misaligned: bool,
}

pub struct AlignmentMonitor {
    lanes: usize,
    zones: usize,
    kp: f64,
    alpha: f64,
    delay: usize,
    limits: AlignmentLimits,
    /// Per zone: first lane of its band and the offset of its values in `g` / `dg`.
    band_lo: Vec<usize>,
    band_at: Vec<usize>,
    band_len: Vec<usize>,
    g: Vec<f64>,
    dg: Vec<f64>,
    /// u(k − d) … u(k) ring, zones each; `head` is u(k).
    u_ring: Vec<f64>,
    head: usize,
    x: Vec<f64>,
    dx: Vec<f64>,
    y_prev: Vec<f64>,
    e: Vec<f64>,
    phi: Vec<f64>,
    started: bool,
    /// Started once: a later start is a restart.
    ever_started: bool,
    /// Traverses left after a restart before the estimate takes them again.
    skip: usize,
    last_traverse: Option<u64>,
    /// Σ λʲ of ⟨e, φ⟩, ⟨φ, φ⟩, ⟨e, φ⟩², ⟨e, φ⟩⟨φ, φ⟩ and ⟨φ, φ⟩² per traverse.
    s_ep: f64,
    s_pp: f64,
    s_ep2: f64,
    s_ep_pp: f64,
    s_pp2: f64,
    /// Σ λʲ: the traverses the estimate stands on.
    s_count: f64,
    estimate: Alignment,
}

/// Fewest (forgetting-weighted) traverses an alarm is judged on: below it the standard error
/// of a handful of traverses means nothing.
pub const MIN_TRAVERSES: f64 = 10.0;

/// Lanes either side of a centre where a Gaussian of width σ² is above 1e-9 of its peak.
fn half_band(sigma2: f64) -> f64 {
    (2.0 * sigma2 * 1e9f64.ln()).sqrt()
}

impl AlignmentMonitor {
    pub fn new(model: &AlignmentModel, limits: AlignmentLimits) -> Self {
        let (lanes, zones) = (model.lanes, model.zone_centres.len());
        let reach = half_band(model.sigma2);
        let (mut band_lo, mut band_at, mut band_len) = (vec![], vec![], vec![]);
        let (mut g, mut dg) = (vec![], vec![]);
        for &c in model.zone_centres {
            let lo = (c - reach).ceil().max(0.0) as usize;
            let hi = ((c + reach).floor().max(-1.0) + 1.0).min(lanes as f64) as usize;
            band_lo.push(lo);
            band_at.push(g.len());
            band_len.push(hi.saturating_sub(lo));
            for m in lo..hi {
                let d = m as f64 - c;
                let v = (-d * d / (2.0 * model.sigma2)).exp();
                g.push(v);
                dg.push(v * d / model.sigma2);
            }
        }
        let delay = model.delay;
        Self {
            lanes,
            zones,
            kp: model.kp,
            alpha: model.alpha,
            delay,
            limits,
            band_lo,
            band_at,
            band_len,
            g,
            dg,
            u_ring: vec![0.0; (delay + 1) * zones],
            head: 0,
            x: vec![0.0; zones],
            dx: vec![0.0; zones],
            y_prev: vec![0.0; lanes],
            e: vec![0.0; lanes],
            phi: vec![0.0; lanes],
            started: false,
            ever_started: false,
            skip: 0,
            last_traverse: None,
            s_ep: 0.0,
            s_pp: 0.0,
            s_ep2: 0.0,
            s_ep_pp: 0.0,
            s_pp2: 0.0,
            s_count: 0.0,
            estimate: Alignment {
                shift_lanes: f64::NAN,
                std_error_lanes: f64::NAN,
                misaligned: false,
            },
        }
    }

    pub fn estimate(&self) -> Alignment {
        self.estimate
    }

    /// Takes traverse number `traverse`: its lane profile (every lane valid and finite, else
    /// the differences restart) and the setpoints that stand for u(k) with it; `trusted` says
    /// the heaters applied them (every node available, none in an emergency), else the
    /// differences restart too. A gap in the traverse numbers restarts them as well. At the
    /// first start the line is taken as settled at the setpoints then in force (the loop
    /// starts from rest); after a later restart the plant may be anywhere in a transient the
    /// model has not seen, so the next `delay + 3/(1 − α)` traverses (three time constants)
    /// only run the model, without adding to the estimate. The accumulated estimate is kept.
    pub fn take(
        &mut self,
        traverse: u64,
        lane_pct: &[f64],
        lane_valid: &[bool],
        u: &[f64],
        trusted: bool,
    ) {
        let usable = trusted
            && lane_pct.len() == self.lanes
            && lane_valid.len() == self.lanes
            && u.len() == self.zones
            && lane_valid.iter().all(|&v| v)
            && lane_pct.iter().chain(u).all(|v| v.is_finite());
        if !usable {
            self.started = false;
            self.last_traverse = None;
            return;
        }
        let consecutive = self.last_traverse.is_some_and(|t| t + 1 == traverse);
        self.last_traverse = Some(traverse);
        let z = self.zones;
        if !(self.started && consecutive) {
            for k in 0..=self.delay {
                self.u_ring[k * z..(k + 1) * z].copy_from_slice(u);
            }
            self.x.copy_from_slice(u);
            self.y_prev.copy_from_slice(lane_pct);
            if self.ever_started {
                self.skip = self.delay + (3.0 / (1.0 - self.alpha)).ceil() as usize;
            }
            self.started = true;
            self.ever_started = true;
            return;
        }
        self.head = (self.head + 1) % (self.delay + 1);
        self.u_ring[self.head * z..(self.head + 1) * z].copy_from_slice(u);
        // u(k − d) is the slot after the newest (the ring holds d + 1 traverses).
        let old = (self.head + 1) % (self.delay + 1);
        let u_old = &self.u_ring[old * z..(old + 1) * z];
        for ((x, dx), &uo) in self.x.iter_mut().zip(&mut self.dx).zip(u_old) {
            let next = self.alpha * *x + (1.0 - self.alpha) * uo;
            *dx = next - *x;
            *x = next;
        }
        self.apply_band(false);
        for ((e, &y), yp) in self.e.iter_mut().zip(lane_pct).zip(&mut self.y_prev) {
            *e = (y - *yp) - *e;
            *yp = y;
        }
        self.apply_band(true);
        if self.skip > 0 {
            self.skip -= 1;
            return;
        }
        let (ep, pp) = self
            .e
            .iter()
            .zip(&self.phi)
            .fold((0.0, 0.0), |(a, b), (&e, &p)| (a + e * p, b + p * p));
        let l = self.limits.forgetting;
        self.s_ep = l * self.s_ep + ep;
        self.s_pp = l * self.s_pp + pp;
        self.s_ep2 = l * self.s_ep2 + ep * ep;
        self.s_ep_pp = l * self.s_ep_pp + ep * pp;
        self.s_pp2 = l * self.s_pp2 + pp * pp;
        self.s_count = l * self.s_count + 1.0;
        self.judge();
    }

    /// Restarts the differences and forgets the estimate (a new model, a new line).
    pub fn reset(&mut self) {
        self.started = false;
        self.last_traverse = None;
        (self.s_ep, self.s_pp) = (0.0, 0.0);
        (self.s_ep2, self.s_ep_pp, self.s_pp2, self.s_count) = (0.0, 0.0, 0.0, 0.0);
        self.estimate = Alignment {
            shift_lanes: f64::NAN,
            std_error_lanes: f64::NAN,
            misaligned: false,
        };
    }

    fn judge(&mut self) {
        if self.s_pp <= 0.0 {
            return;
        }
        let shift = self.s_ep / self.s_pp;
        // Per traverse, what the fit leaves along φ: ⟨e − δ̂φ, φ⟩ = ep − δ̂·pp. Its weighted
        // sum of squares over (Σ pp)² is the variance of δ̂ with traverses taken as independent
        // and the noise along φ as it was, whatever its spread across the lanes (the MD
        // variation's residue is far from white there).
        let left = self.s_ep2 - 2.0 * shift * self.s_ep_pp + shift * shift * self.s_pp2;
        let se = left.max(0.0).sqrt() / self.s_pp;
        let a = &self.limits;
        self.estimate = Alignment {
            shift_lanes: shift,
            std_error_lanes: se,
            misaligned: self.s_count >= MIN_TRAVERSES
                && shift.abs() > a.max_shift_lanes
                && shift.abs() > a.min_z * se,
        };
    }

    /// `e` ← kp·Gr·Δx (or `phi` ← kp·Dr·Δx): the banded product, then the mean over the lanes
    /// removed (Gr = G − 1·μᵀ, so Gr·v = G·v − mean(G·v)).
    fn apply_band(&mut self, derivative: bool) {
        let (out, vals) = if derivative {
            (&mut self.phi, &self.dg)
        } else {
            (&mut self.e, &self.g)
        };
        out.iter_mut().for_each(|o| *o = 0.0);
        for (n, &dx) in self.dx.iter().enumerate() {
            let (lo, at, len) = (self.band_lo[n], self.band_at[n], self.band_len[n]);
            for (o, &v) in out[lo..lo + len].iter_mut().zip(&vals[at..at + len]) {
                *o += self.kp * v * dx;
            }
        }
        let mean = out.iter().sum::<f64>() / out.len().max(1) as f64;
        out.iter_mut().for_each(|o| *o -= mean);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::response::{SpatialResponse, gaussian_g, mean_free};

    const LIMITS: AlignmentLimits = AlignmentLimits {
        max_shift_lanes: 1.0,
        min_z: 1.0,
        forgetting: 0.995,
    };
    const LANES: usize = 245;
    const KP: f64 = 0.15;

    fn centres() -> Vec<f64> {
        let s = SpatialResponse::thesis_49();
        (0..s.zones).map(|n| s.centre_lane(n)).collect()
    }

    fn model(centres: &[f64]) -> AlignmentModel<'_> {
        AlignmentModel {
            lanes: LANES,
            zone_centres: centres,
            kp: KP,
            sigma2: 5.5,
            alpha: 0.83,
            delay: 3,
        }
    }

    /// Plays the model's own dynamics with the responses shifted by `shift` lanes and a
    /// pseudo-random move pattern; returns the monitor's estimate.
    fn play(shift: f64) -> Alignment {
        *play_with(shift, None).last().expect("traverses")
    }

    /// As [`play`], with the setpoints untrusted at traverse `untrusted`; every estimate.
    fn play_with(shift: f64, untrusted: Option<u64>) -> Vec<Alignment> {
        let c = centres();
        let zones = c.len();
        let truth: Vec<f64> = c.iter().map(|v| v + shift).collect();
        let gr = mean_free(gaussian_g(LANES, zones, 5.5, |n| truth[n]));
        let mut m = AlignmentMonitor::new(&model(&c), LIMITS);
        let (mut x, mut ring) = (vec![50.0; zones], vec![vec![50.0; zones]; 4]);
        let mut seed = 7u64;
        let valid = vec![true; LANES];
        let mut seen = Vec::new();
        for k in 0..120u64 {
            // Traverse 0 at the settled 50 %, where the monitor takes the model to start.
            let u: Vec<f64> = (0..zones)
                .map(|_| {
                    if k == 0 {
                        return 50.0;
                    }
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    50.0 + ((seed >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 4.0
                })
                .collect();
            ring.rotate_right(1);
            ring[0] = u.clone();
            for (xi, &uo) in x.iter_mut().zip(&ring[3]) {
                *xi = 0.83 * *xi + 0.17 * uo;
            }
            let dx = nalgebra::DVector::from_iterator(zones, x.iter().map(|v| v - 50.0));
            let y = (&gr * dx) * KP;
            m.take(k, y.as_slice(), &valid, &u, untrusted != Some(k));
            seen.push(m.estimate());
        }
        seen
    }

    #[test]
    fn the_shift_of_the_true_responses_is_estimated_with_its_sign() {
        let right = play(0.5);
        assert!((right.shift_lanes - 0.5).abs() < 0.05, "{right:?}");
        assert!(!right.misaligned, "0.5 lanes is within the 1-lane limit");
        let left = play(-1.5);
        assert!(
            left.shift_lanes < -1.0 && left.shift_lanes > -1.6,
            "{left:?}"
        );
        assert!(left.misaligned, "{left:?}");
        let none = play(0.0);
        assert!(none.shift_lanes.abs() < 1e-6, "{none:?}");
        assert!(!none.misaligned);
    }

    #[test]
    fn after_untrusted_setpoints_the_model_runs_alone_for_three_time_constants() {
        let seen = play_with(-1.5, Some(60));
        // Restarted at 61 (the first trusted traverse after 60): 3 + ⌈3 / 0.17⌉ = 21 traverses
        // without an estimate step, then it takes traverses again.
        for k in 61..=82 {
            assert_eq!(seen[k].shift_lanes, seen[59].shift_lanes, "traverse {k}");
        }
        assert_ne!(seen[83].shift_lanes, seen[59].shift_lanes);
        assert!(seen[119].misaligned, "{:?}", seen[119]);
    }

    #[test]
    fn an_invalid_lane_restarts_the_differences_without_a_step() {
        let c = centres();
        let mut m = AlignmentMonitor::new(&model(&c), LIMITS);
        let (y, u) = (vec![0.0; LANES], vec![50.0; c.len()]);
        let mut valid = vec![true; LANES];
        m.take(0, &y, &valid, &u, true);
        valid[3] = false;
        m.take(1, &y, &valid, &u, true);
        assert!(m.estimate().shift_lanes.is_nan());
        let mut nan = y.clone();
        nan[0] = f64::NAN;
        m.take(2, &nan, &vec![true; LANES], &u, true);
        assert!(m.estimate().shift_lanes.is_nan());
    }
}
