//! Typed, validated configuration of the controllers' model and tuning.
//!
//! The structs deserialise with `deny_unknown_fields`; `validate()` must be called before use
//! (the controllers' constructors call it) and names the failing key and the reason.

use serde::{Deserialize, Serialize};

use nalgebra::DMatrix;

use crate::response::{FirstOrderDelay, SpatialResponse, gaussian_g, mean_free};

/// A configuration value outside its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A number outside its allowed range (NaN and infinities are always outside).
    #[error("{field}: must be {expected}, got {got}")]
    OutOfRange {
        /// Key path, e.g. `model.kp`.
        field: &'static str,
        /// The allowed range in words.
        expected: &'static str,
        /// The value given.
        got: f64,
    },
}

fn check(
    field: &'static str,
    expected: &'static str,
    got: f64,
    ok: bool,
) -> Result<(), ConfigError> {
    // `ok` is computed with comparisons, which are false for NaN; the extra finiteness test
    // keeps infinities out of open-ended ranges.
    if ok && got.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            field,
            expected,
            got,
        })
    }
}

/// The controllers' internal model `y = z^-d g(z^-1) kp Gr u` (Eq. 5.1–5.2, Gr of Eq. 4.4).
/// It may differ from the plant's (model–plant mismatch).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlModel {
    /// Number of actuator zones N.
    pub zones: usize,
    /// Number of measurement lanes M.
    pub lanes: usize,
    /// Process gain kp (% thickness per % setpoint), positive: more heater → thicker.
    pub kp: f64,
    /// Width σ² of the Gaussian spatial response, lanes².
    pub sigma2: f64,
    /// Lanes per zone c.
    pub lanes_per_zone: f64,
    /// Centre offset of the zone responses, lanes (see [`SpatialResponse::centre_offset`]).
    pub centre_offset: f64,
    /// Pole α of g(z^-1) (Eq. 5.2), per traverse.
    pub alpha: f64,
    /// Pure delay d in traverses (≥ 1: the traverse that computes u cannot already show it).
    pub delay: usize,
    /// Lane (0-based, fractional, increasing) of each zone's peak where the zone → lane map is
    /// bent, as on a necked-in line (the table a bump test measures); `None`: the straight line
    /// of `lanes_per_zone` and `centre_offset`.
    #[serde(default)]
    pub zone_centres: Option<Vec<f64>>,
}

/// `[control.model]` as written in a file: [`ControlModel`] without the line's size (zones and
/// lanes come from `[line]`). The one definition of these keys for both files that carry them:
/// `line.toml`, where a key left out takes the default below (the shipped file's value), and
/// the model file `filmcd ident bump` writes, where the runtime's loader requires every key
/// (an identified model that silently took a default would not be identified).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelSection {
    /// Process gain kp (% thickness per % setpoint at the zone centre).
    pub kp: f64,
    /// Gaussian width σ² of Eq. 4.2, lanes².
    pub sigma2: f64,
    /// Slope of the zone → lane line (lanes per zone).
    pub lanes_per_zone: f64,
    /// Its offset in the convention of `SpatialResponse::centre_offset`.
    pub centre_offset: f64,
    /// Pole α of g(z⁻¹) of Eq. 5.2, per traverse.
    pub alpha: f64,
    /// Delay d in traverses; signed so that a negative value in a file is reported, not
    /// rejected by the parser as a type error.
    pub delay: i64,
}

impl Default for ModelSection {
    fn default() -> Self {
        Self {
            kp: 0.15,
            sigma2: 5.5,
            lanes_per_zone: 5.0,
            centre_offset: -2.0,
            alpha: 0.83,
            delay: 3,
        }
    }
}

impl ControlModel {
    /// The thesis' real-life line (49 zones, 245 lanes, kp 0.15, σ² 5.5) with the given dynamics.
    pub fn thesis_49(alpha: f64, delay: usize) -> Self {
        let s = SpatialResponse::thesis_49();
        Self {
            zones: s.zones,
            lanes: s.lanes,
            kp: 0.15,
            sigma2: s.sigma2,
            lanes_per_zone: s.lanes_per_zone,
            centre_offset: s.centre_offset,
            alpha,
            delay,
            zone_centres: None,
        }
    }

    /// Lane (0-based, fractional) at which zone `n` (0-based) has its peak: the table's entry,
    /// or [`SpatialResponse::centre_lane`] of the straight line.
    pub fn centre_lane(&self, n: usize) -> f64 {
        match self.zone_centres.as_ref().and_then(|c| c.get(n)) {
            Some(&lane) => lane,
            None => self.line().centre_lane(n),
        }
    }

    /// The straight zone → lane line of `lanes_per_zone` and `centre_offset`.
    fn line(&self) -> SpatialResponse {
        SpatialResponse {
            zones: self.zones,
            lanes: self.lanes,
            lanes_per_zone: self.lanes_per_zone,
            sigma2: self.sigma2,
            centre_offset: self.centre_offset,
        }
    }

    /// G of Eq. 4.2 (M × N): the Gaussian of width σ² around each zone's centre lane.
    pub fn g(&self) -> DMatrix<f64> {
        gaussian_g(self.lanes, self.zones, self.sigma2, |n| self.centre_lane(n))
    }

    /// Gr of Eq. 4.4: G with each column's mean removed.
    pub fn gr(&self) -> DMatrix<f64> {
        mean_free(self.g())
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let z = self.zones as f64;
        check(
            "model.zones",
            "an integer of at least 3",
            z,
            self.zones >= 3,
        )?;
        check(
            "model.lanes",
            "an integer of at least model.zones",
            self.lanes as f64,
            self.lanes >= self.zones,
        )?;
        check("model.kp", "a positive number", self.kp, self.kp > 0.0)?;
        check(
            "model.sigma2",
            "a positive number (lanes²)",
            self.sigma2,
            self.sigma2 > 0.0,
        )?;
        check(
            "model.lanes_per_zone",
            "a positive number",
            self.lanes_per_zone,
            self.lanes_per_zone > 0.0,
        )?;
        check(
            "model.centre_offset",
            "a finite number",
            self.centre_offset,
            true,
        )?;
        check(
            "model.alpha",
            "in 0 <= alpha < 1",
            self.alpha,
            (0.0..1.0).contains(&self.alpha),
        )?;
        check(
            "model.delay",
            "an integer in 1..=64 traverses",
            self.delay as f64,
            (1..=64).contains(&self.delay),
        )?;
        let Some(centres) = &self.zone_centres else {
            return Ok(());
        };
        check(
            "model.zone_centres",
            "one centre lane per zone (length model.zones)",
            centres.len() as f64,
            centres.len() == self.zones,
        )?;
        let top = self.lanes as f64 - 1.0;
        for (n, &c) in centres.iter().enumerate() {
            let after_previous = n == 0 || c > centres[n - 1];
            check(
                "model.zone_centres",
                "finite lanes in 0..=lanes − 1, strictly increasing",
                c,
                after_previous && (0.0..=top).contains(&c),
            )?;
        }
        Ok(())
    }

    /// Temporal part.
    pub fn dynamics(&self) -> FirstOrderDelay {
        FirstOrderDelay {
            alpha: self.alpha,
            delay: self.delay,
        }
    }
}

/// Tuning of the industrial controller (Eq. 5.5–5.7).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IndustrialTuning {
    /// Main loop gain k.
    pub k: f64,
    /// β of Eq. 5.5–5.6: weight of the current error against the smoothed previous one.
    pub beta: f64,
    /// γ of the tri-diagonal smoothing Γ (diagonal 1 − γ, beside it γ/2).
    pub gamma: f64,
    /// μ of Eq. 5.7: regularisation of the least-squares inverse.
    pub mu: f64,
}

impl IndustrialTuning {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(
            "industrial.k",
            "in 0 < k < 2",
            self.k,
            self.k > 0.0 && self.k < 2.0,
        )?;
        check(
            "industrial.beta",
            "in 0 <= beta <= 1",
            self.beta,
            (0.0..=1.0).contains(&self.beta),
        )?;
        check(
            "industrial.gamma",
            "in 0 <= gamma <= 0.5",
            self.gamma,
            (0.0..=0.5).contains(&self.gamma),
        )?;
        check("industrial.mu", "a positive number", self.mu, self.mu > 0.0)
    }
}

/// Tuning and constraints of the IMC controller (§5.1.2, Eq. 5.8, Eq. 5.32).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImcTuning {
    /// Mean of the automatic zones' setpoints, % (the "operating mean" of §5.2.3, 40–60 %).
    pub operating_mean_pct: f64,
    /// Largest move of a zone per traverse, % (none if absent).
    #[serde(default)]
    pub max_move_pct: Option<f64>,
    /// Largest |u(i−1) − 2u(i) + u(i+1)|, % (none if absent).
    #[serde(default)]
    pub bending_limit_pct: Option<f64>,
    /// β of the low-pass filter Gf (Eq. 5.32) in the dynamic compensator Gc (Eq. 5.33).
    pub filter_beta: f64,
    /// Clarabel iteration limit.
    pub max_iter: u32,
    /// Clarabel time limit per solve, ms.
    pub time_limit_ms: f64,
}

impl ImcTuning {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let m = self.operating_mean_pct;
        check(
            "imc.operating_mean_pct",
            "in 40..=60 %",
            m,
            (40.0..=60.0).contains(&m),
        )?;
        if let Some(d) = self.max_move_pct {
            check(
                "imc.max_move_pct",
                "in 0 < max_move_pct <= 100 %",
                d,
                d > 0.0 && d <= 100.0,
            )?;
        }
        if let Some(b) = self.bending_limit_pct {
            check(
                "imc.bending_limit_pct",
                "in 0 < bending_limit_pct <= 200 %",
                b,
                b > 0.0 && b <= 200.0,
            )?;
        }
        let fb = self.filter_beta;
        check(
            "imc.filter_beta",
            "in 0 <= filter_beta < 1",
            fb,
            (0.0..1.0).contains(&fb),
        )?;
        let it = self.max_iter as f64;
        check(
            "imc.max_iter",
            "an integer in 1..=10000",
            it,
            (1..=10_000).contains(&self.max_iter),
        )?;
        let t = self.time_limit_ms;
        check("imc.time_limit_ms", "a positive number of ms", t, t > 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn imc() -> ImcTuning {
        ImcTuning {
            operating_mean_pct: 50.0,
            max_move_pct: Some(5.0),
            bending_limit_pct: None,
            filter_beta: 0.5,
            max_iter: 50,
            time_limit_ms: 100.0,
        }
    }

    #[test]
    fn nan_and_infinity_fail_every_range() {
        let mut m = ControlModel::thesis_49(0.5, 2);
        assert!(m.validate().is_ok());
        m.kp = f64::NAN;
        let e = m.validate().unwrap_err().to_string();
        assert!(e.starts_with("model.kp: must be a positive number"), "{e}");
        let mut t = imc();
        t.time_limit_ms = f64::INFINITY;
        assert!(
            t.validate()
                .unwrap_err()
                .to_string()
                .contains("imc.time_limit_ms")
        );
        let mut t = imc();
        t.max_move_pct = Some(f64::NAN);
        assert!(
            t.validate()
                .unwrap_err()
                .to_string()
                .contains("imc.max_move_pct")
        );
        let i = IndustrialTuning {
            k: 0.5,
            beta: 1.0,
            gamma: 0.1,
            mu: f64::NEG_INFINITY,
        };
        assert!(
            i.validate()
                .unwrap_err()
                .to_string()
                .contains("industrial.mu")
        );
    }

    #[test]
    fn gr_peaks_on_the_zone_centre_table_and_equals_the_line_when_the_table_is_the_line() {
        let line = ControlModel::thesis_49(0.5, 2);
        let table: Vec<f64> = (0..49).map(|n| line.centre_lane(n)).collect();
        let same = ControlModel {
            zone_centres: Some(table.clone()),
            ..line.clone()
        };
        assert!(same.validate().is_ok());
        // The shared die response model (the plant's) and the controllers' agree on the line.
        let shared = SpatialResponse::thesis_49().gr();
        assert!((line.gr() - &shared).abs().max() < 1e-15);
        assert!((same.gr() - &shared).abs().max() < 1e-15);
        // A necked-in table: zone 1's centre moves 2.6 lanes inward, and so does its peak.
        let mut bent = table;
        bent[1] += 2.6;
        let bent = ControlModel {
            zone_centres: Some(bent),
            ..line
        };
        assert!(bent.validate().is_ok());
        let g = bent.g();
        let peak = (0..245)
            .max_by(|&a, &b| g[(a, 1)].total_cmp(&g[(b, 1)]))
            .unwrap();
        assert_eq!(peak, 10, "centre {}", bent.centre_lane(1));
    }

    #[test]
    fn zone_centre_tables_of_the_wrong_length_out_of_order_or_nan_are_rejected() {
        let line = ControlModel::thesis_49(0.5, 2);
        let table: Vec<f64> = (0..49).map(|n| line.centre_lane(n)).collect();
        let with = |t: Vec<f64>| {
            ControlModel {
                zone_centres: Some(t),
                ..line.clone()
            }
            .validate()
            .unwrap_err()
            .to_string()
        };
        assert!(with(table[..48].to_vec()).contains("length model.zones"));
        let mut swapped = table.clone();
        swapped.swap(3, 4);
        assert!(with(swapped).starts_with("model.zone_centres: must be finite lanes"));
        let mut nan = table.clone();
        nan[7] = f64::NAN;
        assert!(with(nan).contains("got NaN"));
        let mut outside = table;
        outside[48] = 245.0;
        assert!(with(outside).contains("got 245"));
    }

    #[test]
    fn operating_mean_outside_40_60_is_rejected_with_its_value() {
        let mut t = imc();
        t.operating_mean_pct = 65.0;
        let e = t.validate().unwrap_err().to_string();
        assert_eq!(e, "imc.operating_mean_pct: must be in 40..=60 %, got 65");
    }

    #[test]
    fn unknown_keys_and_zero_delay_are_rejected() {
        let e = parse_with_extra_key().unwrap_err().to_string();
        assert!(e.contains("extra"), "{e}");
        let m = ControlModel {
            delay: 0,
            ..ControlModel::thesis_49(0.5, 2)
        };
        assert!(
            m.validate()
                .unwrap_err()
                .to_string()
                .contains("model.delay")
        );
    }

    // serde_json is not a dependency of the core crate: feed a flat map through serde's own
    // value deserializer to check `deny_unknown_fields`.
    fn parse_with_extra_key() -> Result<IndustrialTuning, serde::de::value::Error> {
        use serde::de::IntoDeserializer;
        use serde::de::value::MapDeserializer;
        let pairs: Vec<(&str, f64)> = vec![
            ("k", 0.5),
            ("beta", 1.0),
            ("gamma", 0.1),
            ("mu", 0.01),
            ("extra", 1.0),
        ];
        let de: MapDeserializer<'_, _, serde::de::value::Error> =
            MapDeserializer::new(pairs.into_iter().map(|(k, v)| (k, v.into_deserializer())));
        IndustrialTuning::deserialize(de)
    }
}
