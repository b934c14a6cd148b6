//! A unit operation on an MD × CD mesh: mass transfer (Eq. 3.10) and heat transfer (Eq. 3.29
//! with 3.11–3.26) for basis weight W and temperature T per lane.
//!
//! Numerics: the MD mesh is Lagrangian. Each MD step h the die emits one row of material (one
//! parcel per lane); a parcel keeps its W through a unit (Eq. 3.10 without a deformation has no
//! source) and moves v·h per step, so transport is an exact delay at any speed — no
//! interpolation, no numerical diffusion. A parcel that reaches the unit's exit during a step is
//! heated up to the exit, handed on, and heated in the next unit for the rest of the step. The
//! heat sources are integrated with the linearised exchange coefficient a (convection, contact
//! and radiation, Eq. 3.23–3.26) by the A-stable (1,1) Padé step
//! T ← T_eq + (T − T_eq)(1 − kτ/2)/(1 + kτ/2), k = a/(C_p W), second order and stable for stiff
//! contact at any τ. The exit state (the location means of Table 4.3) is the front parcel heated
//! on to the exit, so it is exact at any phase of the parcels.

use multiversion::multiversion;

use super::params::{UnitParams, emissivity, specific_heat};

const STEFAN_BOLTZMANN: f64 = 5.670_374e-8;
const KELVIN: f64 = 273.15;
use crate::line::SLOWEST_SPEED;

/// Material constants the heat module needs.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Material {
    pub density: f64,
    pub conductivity: f64,
    pub glass_c: f64,
}

#[derive(Debug, Clone)]
pub(crate) struct Mesh {
    pub unit: UnitParams,
    pub lanes: usize,
    /// Ring of parcel rows: slot `head` is the oldest (nearest the exit), `count` are in use.
    capacity: usize,
    head: usize,
    count: usize,
    /// Distance of each slot's row from the unit entry, m.
    x: Vec<f64>,
    /// Slot-major rows of W (kg/m²) and T (°C).
    w: Vec<f64>,
    t: Vec<f64>,
    /// faces·ε·σ per parcel and lane (Eq. 3.23), fixed by its W while it is in the unit.
    rad: Vec<f64>,
    /// The parcel's conductances that depend on its W alone (fixed while it is in the unit):
    /// roll contact h_wp (Eq. 3.26; 0 without a roll) and faces·h_sp (Eq. 3.25), per parcel and
    /// lane, so the hot loop does not divide for them every step.
    hwp: Vec<f64>,
    hsp: Vec<f64>,
    exit_w: Vec<f64>,
    exit_t: Vec<f64>,
}

impl Mesh {
    pub(crate) fn new(unit: UnitParams, lanes: usize, nominal_speed: f64, step_s: f64) -> Self {
        // The slowest the line accepts (`check_speed`) sizes the parcel rings.
        let slowest = nominal_speed * SLOWEST_SPEED * step_s;
        let capacity = (unit.length_m / slowest).ceil() as usize + 2;
        Self {
            unit,
            lanes,
            capacity,
            head: 0,
            count: 0,
            x: vec![0.0; capacity],
            w: vec![0.0; capacity * lanes],
            t: vec![0.0; capacity * lanes],
            rad: vec![0.0; capacity * lanes],
            hwp: vec![0.0; capacity * lanes],
            hsp: vec![0.0; capacity * lanes],
            exit_w: vec![0.0; lanes],
            exit_t: vec![0.0; lanes],
        }
    }

    /// W and T at the unit's exit.
    pub(crate) fn exit(&self) -> (&[f64], &[f64]) {
        (&self.exit_w, &self.exit_t)
    }

    fn slot(&self, k: usize) -> usize {
        (self.head + k) % self.capacity
    }

    /// Move every parcel on by one MD step `h` at `speed`. Parcels reaching the exit are heated
    /// up to it and passed to `hand_on(w, t, time_left_s)` (W, T at the exit and the part of the
    /// step still to be spent downstream), then dropped. Does not allocate.
    pub(crate) fn advance(
        &mut self,
        speed: f64,
        h: f64,
        m: &Material,
        mut hand_on: impl FnMut(&[f64], &[f64], f64),
    ) {
        let lanes = self.lanes;
        let length = self.unit.length_m;
        while self.count > 0 && self.x[self.head] + speed * h >= length {
            let s = self.head;
            let inside = ((length - self.x[s]) / speed).clamp(0.0, h);
            let c = HeatCoeffs::of(&self.unit, m);
            let row = s * lanes..(s + 1) * lanes;
            let t = &mut self.t[row.clone()];
            let (w, rad) = (&self.w[row.clone()], &self.rad[row.clone()]);
            let (hwp, hsp) = (&self.hwp[row.clone()], &self.hsp[row]);
            heat_run(&c, inside, t, w, rad, hwp, hsp);
            hand_on(w, t, h - inside);
            self.head = (self.head + 1) % self.capacity;
            self.count -= 1;
        }
        // The ring's rows in use as (at most) two contiguous runs.
        let (start, end) = (self.head, self.head + self.count);
        let moved = speed * h;
        let (wrapped, tail) = self.x.split_at_mut(start);
        let wrapped = &mut wrapped[..end.saturating_sub(self.capacity)];
        let tail = &mut tail[..end.min(self.capacity) - start];
        for x in tail.iter_mut().chain(wrapped) {
            *x += moved;
        }
        self.heat_parcels(h, m);
    }

    /// Heat every parcel in the ring for `h` (the hot loop: contiguous runs of slots).
    fn heat_parcels(&mut self, h: f64, m: &Material) {
        let lanes = self.lanes;
        let start = self.head;
        let end = start + self.count;
        let runs = [
            (start, end.min(self.capacity)),
            (0, end.saturating_sub(self.capacity)),
        ];
        let c = HeatCoeffs::of(&self.unit, m);
        for (a, b) in runs {
            let cells = a * lanes..b * lanes;
            let t = &mut self.t[cells.clone()];
            let (w, rad) = (&self.w[cells.clone()], &self.rad[cells.clone()]);
            let (hwp, hsp) = (&self.hwp[cells.clone()], &self.hsp[cells]);
            heat_run(&c, h, t, w, rad, hwp, hsp);
        }
    }

    /// Add a parcel at the entry: W = `w[j]·w_factor(j)`, T = `t[j]`, then heated for
    /// `time_s` in this unit (it has travelled speed·time_s). Does not allocate. A full ring
    /// (only at speeds below the sized minimum) drops the oldest parcel.
    pub(crate) fn push(
        &mut self,
        w: &[f64],
        t: &[f64],
        w_factor: impl Fn(usize) -> f64,
        time_s: f64,
        speed: f64,
        m: &Material,
    ) {
        if self.count == self.capacity {
            self.head = (self.head + 1) % self.capacity;
            self.count -= 1;
        }
        let s = self.slot(self.count);
        self.count += 1;
        self.x[s] = speed * time_s;
        let row = s * self.lanes..(s + 1) * self.lanes;
        let c = HeatCoeffs::of(&self.unit, m);
        // In passes, so that all but the emissivity's `exp` vectorise (each parcel's arithmetic
        // is the same as in one pass).
        let w_row = &mut self.w[row.clone()];
        for (j, (w_row, w)) in w_row.iter_mut().zip(w).enumerate() {
            *w_row = w * w_factor(j);
        }
        let rad = &mut self.rad[row.clone()];
        for (rad, w) in rad.iter_mut().zip(&*w_row) {
            *rad = HeatCoeffs::radiation_of(&self.unit, *w, m);
        }
        let (hwp, hsp) = (&mut self.hwp[row.clone()], &mut self.hsp[row.clone()]);
        fixed_run(&c, w_row, hwp, hsp);
        let fixed = (&*hwp, &*hsp);
        heat_into(&c, time_s, t, &mut self.t[row], w_row, rad, fixed);
    }

    /// Refresh the exit state: the front parcel heated on to the exit.
    pub(crate) fn update_exit(&mut self, speed: f64, m: &Material) {
        if self.count == 0 {
            return;
        }
        let s = self.head;
        let row = s * self.lanes..(s + 1) * self.lanes;
        let to_exit = ((self.unit.length_m - self.x[s]) / speed).max(0.0);
        let c = HeatCoeffs::of(&self.unit, m);
        let (w, t, rad) = (
            &self.w[row.clone()],
            &self.t[row.clone()],
            &self.rad[row.clone()],
        );
        let fixed = (&self.hwp[row.clone()], &self.hsp[row]);
        self.exit_w.copy_from_slice(w);
        heat_into(&c, to_exit, t, &mut self.exit_t, w, rad, fixed);
    }

    /// Fill the unit with its steady state for a constant entry row (`w_in`, `t_in`) at
    /// `speed`, the newest parcel having spent `time_in_s` (0 < · ≤ h) inside. Returns the part of
    /// a step the parcel leaving now spends downstream (the next unit's `time_in_s`).
    pub(crate) fn fill_steady(
        &mut self,
        speed: f64,
        h: f64,
        w_in: &[f64],
        t_in: &[f64],
        time_in_s: f64,
        m: &Material,
    ) -> f64 {
        let residence = self.unit.length_m / speed;
        // Parcels at speed·(time_in + k·h) < L, k = 0..n.
        let n = (((residence - time_in_s) / h).ceil() as usize).clamp(1, self.capacity);
        let lanes = self.lanes;
        let c = HeatCoeffs::of(&self.unit, m);
        self.head = 0;
        self.count = n;
        for k in 0..n {
            // Slot n−1−k holds the parcel k steps old (slot 0, the head, is the oldest).
            let s = n - 1 - k;
            self.x[s] = speed * (time_in_s + k as f64 * h);
            for j in 0..lanes {
                let (w, t_prev, dt) = if k == 0 {
                    (w_in[j], t_in[j], time_in_s)
                } else {
                    (self.w[(s + 1) * lanes + j], self.t[(s + 1) * lanes + j], h)
                };
                let rad = HeatCoeffs::radiation_of(&self.unit, w, m);
                let i = s * lanes + j;
                self.w[i] = w;
                self.rad[i] = rad;
                (self.hwp[i], self.hsp[i]) = c.fixed_of(w);
                self.t[i] = c.step(w, t_prev, rad, dt);
            }
        }
        self.update_exit(speed, m);
        let inside = ((self.unit.length_m - self.x[0]) / speed).clamp(0.0, h);
        h - inside
    }
}

/// Heat a contiguous run of parcels for `dt` (the hot loop). Also compiled for AVX2 and picked
/// at run time: the build targets baseline x86-64, whose SSE2 holds two f64 per instruction,
/// AVX2 four. FMA stays off: a fused multiply-add rounds once where mul then add rounds twice,
/// so the results would differ from the baseline build's; packed mul, add and div round each
/// element as the scalar ones do, so both copies give the same bits.
#[multiversion(targets("x86_64+avx2"))]
fn heat_run(
    c: &HeatCoeffs,
    dt: f64,
    t: &mut [f64],
    w: &[f64],
    rad: &[f64],
    hwp: &[f64],
    hsp: &[f64],
) {
    // At 1500 lanes the rows outgrow the caches and every load costs: a unit without a roll or
    // without radiation stores exact zeros there, so its loop does not read them.
    match (c.roll.is_some(), c.radiation) {
        (true, true) => heat_cells::<true, true>(c, dt, t, w, rad, hwp, hsp),
        (true, false) => heat_cells::<true, false>(c, dt, t, w, rad, hwp, hsp),
        (false, true) => heat_cells::<false, true>(c, dt, t, w, rad, hwp, hsp),
        (false, false) => heat_cells::<false, false>(c, dt, t, w, rad, hwp, hsp),
    }
}

/// [`heat_run`]'s loop; without `ROLL` (`RAD`) h_wp (rad) is the 0 the unit stores for every
/// parcel, so the arithmetic is the same and only the load goes.
#[inline(always)]
fn heat_cells<const ROLL: bool, const RAD: bool>(
    c: &HeatCoeffs,
    dt: f64,
    t: &mut [f64],
    w: &[f64],
    rad: &[f64],
    hwp: &[f64],
    hsp: &[f64],
) {
    for ((((t, w), rad), hwp), hsp) in t.iter_mut().zip(w).zip(rad).zip(hwp).zip(hsp) {
        let rad = if RAD { *rad } else { 0.0 };
        let hwp = if ROLL { *hwp } else { 0.0 };
        *t = c.step_fixed(*w, *t, rad, (hwp, *hsp), dt);
    }
}

/// A row's [`HeatCoeffs::fixed_of`] for its W (with [`heat_run`]'s AVX2 copy).
#[multiversion(targets("x86_64+avx2"))]
fn fixed_run(c: &HeatCoeffs, w: &[f64], hwp: &mut [f64], hsp: &mut [f64]) {
    for ((w, hwp), hsp) in w.iter().zip(hwp).zip(hsp) {
        (*hwp, *hsp) = c.fixed_of(*w);
    }
}

/// A row heated for `dt` from `t_in` into `out` (with [`heat_run`]'s AVX2 copy); `fixed` the
/// rows of h_wp and faces·h_sp.
#[multiversion(targets("x86_64+avx2"))]
fn heat_into(
    c: &HeatCoeffs,
    dt: f64,
    t_in: &[f64],
    out: &mut [f64],
    w: &[f64],
    rad: &[f64],
    fixed: (&[f64], &[f64]),
) {
    let cells = t_in.iter().zip(w).zip(rad).zip(fixed.0).zip(fixed.1);
    for (out, ((((t, w), rad), hwp), hsp)) in out.iter_mut().zip(cells) {
        *out = c.step_fixed(*w, *t, *rad, (*hwp, *hsp), dt);
    }
}

/// The parts of Eq. 3.23–3.26 that do not depend on the parcel, gathered once per unit and
/// step. A parcel's W is constant inside a unit, so what depends on W alone is cached per parcel
/// (the thickness-dependent emissivity, the contact and surface conductances): a parcel's step
/// in the hot loop is one division and no `exp`.
#[derive(Debug, Clone, Copy)]
struct HeatCoeffs {
    /// Roll contact: 1/h_irp + 1/h_iwr + d_r/k_r (Eq. 3.26 without the polymer term), water °C.
    roll: Option<(f64, f64)>,
    /// Eq. 3.23's radiation term is on (else every parcel's `rad` is 0).
    radiation: bool,
    inv_h_isp: f64,
    faces: f64,
    air_c: f64,
    air_k: f64,
    /// 1/h_half per unit W: (d_p/2)/k_p = W/(2ρk_p), m²K/W per kg/m².
    half_per_w: f64,
    crystallinity: f64,
    glass_c: f64,
}

impl HeatCoeffs {
    fn of(u: &UnitParams, m: &Material) -> Self {
        Self {
            roll: u.roll.map(|r| {
                (
                    1.0 / r.h_irp + 1.0 / r.h_iwr + 1.0 / r.k_r_over_d_r,
                    r.water_c,
                )
            }),
            radiation: u.air.radiation,
            inv_h_isp: 1.0 / u.air.h_isp,
            faces: u.air.faces,
            air_c: u.air.air_c,
            air_k: u.air.air_c + KELVIN,
            half_per_w: 1.0 / (2.0 * m.density * m.conductivity),
            crystallinity: u.crystallinity,
            glass_c: m.glass_c,
        }
    }

    /// faces·ε(h)·σ of Eq. 3.23 for a parcel of basis weight `w` (0 without radiation).
    fn radiation_of(u: &UnitParams, w: f64, m: &Material) -> f64 {
        if u.air.radiation && w > 0.0 {
            u.air.faces * emissivity(w / m.density * 1e6) * STEFAN_BOLTZMANN
        } else {
            0.0
        }
    }

    /// Heat transfer over `dt` seconds for one parcel (Eq. 3.29 without the transport term);
    /// `rad` from [`Self::radiation_of`]. With a = Σ h, b = Σ h·T_source and C = C_p·W, the
    /// Padé step T_eq + (T − T_eq)(1 − a·dt/2C)/(1 + a·dt/2C) is (T(2C − a·dt) + 2b·dt)/(2C + a·dt).
    #[inline(always)]
    fn step(&self, w: f64, t: f64, rad: f64, dt: f64) -> f64 {
        self.step_fixed(w, t, rad, self.fixed_of(w), dt)
    }

    /// (h_wp, faces·h_sp) of a parcel of basis weight `w`: Eq. 3.26 water → roll → polymer
    /// centre in series (0 without a roll) and Eq. 3.25 surface → polymer centre.
    #[inline(always)]
    fn fixed_of(&self, w: f64) -> (f64, f64) {
        let half = w * self.half_per_w;
        let h_wp = self.roll.map_or(0.0, |(rest, _)| 1.0 / (rest + half));
        (h_wp, self.faces * (1.0 / (self.inv_h_isp + half)))
    }

    /// [`Self::step`] with the parcel's [`Self::fixed_of`] given.
    #[inline(always)]
    fn step_fixed(&self, w: f64, t: f64, rad: f64, (h_wp, h_sp): (f64, f64), dt: f64) -> f64 {
        // Written without early returns (selects instead), so the hot loop vectorises.
        // Eq. 3.23 radiation, linearised exactly as T_s⁴ − T⁴ = (T_s² + T²)(T_s + T)(T_s − T).
        let tp = t + KELVIN;
        let h_air = h_sp + rad * (self.air_k * self.air_k + tp * tp) * (self.air_k + tp);
        let water_c = self.roll.map_or(0.0, |(_, c)| c);
        let a = h_wp + h_air;
        let b = h_wp * water_c + h_air * self.air_c;
        let c2 = 2.0 * specific_heat(t, self.crystallinity, self.glass_c) * w;
        let adt = a * dt;
        let next = (t * (c2 - adt) + 2.0 * b * dt) / (c2 + adt);
        if w.is_nan() || w <= 0.0 { t } else { next }
    }
}
