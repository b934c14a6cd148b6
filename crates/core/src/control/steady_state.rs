//! The controller model's steady state for a step's setpoints: what the CD profile would
//! settle to if the setpoints just computed were held and the disturbance stayed as estimated,
//! `y_ss = kp·Gr·u_ss + d̂` with `d̂ = y − kp·Gr·w`, where `w` is the model input whose response
//! the measured profile `y` shows. Its CD 2σ is the "predicted optimum" the screens draw beside
//! the measured 2σ: the controller model's prediction, not the plant's truth (a model mismatch
//! shows as a gap between the two).
//!
//! Computed over the lanes the lane map's filtered 2σ uses (valid, finite) and with the same
//! statistic (`lanemap::stats::two_sigma_and_range`, 2σ about the lanes' own mean in % of the
//! scan mean), so the two can be read on one axis. Preallocated: nothing is allocated per step.

use nalgebra::{DMatrix, DVector};

use crate::lanemap::stats::two_sigma_and_range;

/// Buffers and the last prediction.
pub(crate) struct SteadyState {
    du: DVector<f64>,
    dy: DVector<f64>,
    y_ss: Vec<f64>,
    lanes_used: Vec<bool>,
    two_sigma_pct: Option<f64>,
}

impl SteadyState {
    pub(crate) fn new(zones: usize, lanes: usize) -> Self {
        Self {
            du: DVector::zeros(zones),
            dy: DVector::zeros(lanes),
            y_ss: vec![0.0; lanes],
            lanes_used: vec![false; lanes],
            two_sigma_pct: None,
        }
    }

    /// Predicts `y_ss = y + kp·Gr·(u_ss − w)` (the same as `kp·Gr·u_ss + d̂`) and keeps its 2σ;
    /// `None` with fewer than two usable lanes or a non-finite result.
    pub(crate) fn predict(
        &mut self,
        kp_gr: &DMatrix<f64>,
        u_ss: &[f64],
        w: impl Fn(usize) -> f64,
        profile_pct: &[f64],
        lane_valid: &[bool],
    ) -> Option<f64> {
        for (j, d) in self.du.iter_mut().enumerate() {
            *d = u_ss[j] - w(j);
        }
        self.dy.gemv(1.0, kp_gr, &self.du, 0.0);
        let mut used = 0usize;
        for lane in 0..self.y_ss.len() {
            let ok = lane_valid[lane] && profile_pct[lane].is_finite();
            self.lanes_used[lane] = ok;
            self.y_ss[lane] = if ok {
                profile_pct[lane] + self.dy[lane]
            } else {
                0.0
            };
            used += usize::from(ok);
        }
        let (two_sigma, _) = two_sigma_and_range(&self.y_ss, &self.lanes_used);
        self.two_sigma_pct = (used >= 2 && two_sigma.is_finite()).then_some(two_sigma);
        self.two_sigma_pct
    }

    /// Forgets the prediction (a hold, a reset: no step, nothing predicted).
    pub(crate) fn clear(&mut self) {
        self.two_sigma_pct = None;
    }

    pub(crate) fn two_sigma_pct(&self) -> Option<f64> {
        self.two_sigma_pct
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{
        CdController, ControlInput, ControlModel, Imc, ImcTuning, Industrial, IndustrialTuning,
        StepStatus, ZoneState,
    };

    fn model() -> ControlModel {
        ControlModel::thesis_49(0.5, 2)
    }

    fn imc() -> Imc {
        let t = ImcTuning {
            operating_mean_pct: 50.0,
            max_move_pct: Some(5.0),
            bending_limit_pct: None,
            filter_beta: 0.5,
            max_iter: 100,
            time_limit_ms: 1000.0,
        };
        Imc::new(model(), t).unwrap()
    }

    fn industrial() -> Industrial {
        let t = IndustrialTuning {
            k: 0.5,
            beta: 0.7,
            gamma: 0.05,
            mu: 0.02,
        };
        Industrial::new(model(), t).unwrap()
    }

    /// A smooth, mean-free profile with two invalid lanes (one NaN), % deviation.
    fn profile(lanes: usize) -> (Vec<f64>, Vec<bool>) {
        let mut y: Vec<f64> = (0..lanes)
            .map(|i| 0.8 * (i as f64 / 17.0).sin() + 0.3 * (i as f64 / 5.0).cos())
            .collect();
        let mut valid = vec![true; lanes];
        valid[40] = false;
        valid[41] = false;
        y[41] = f64::NAN;
        (y, valid)
    }

    /// 2σ of `y + kp·Gr·(u − w)` over the valid lanes, computed here without the module's code:
    /// plain loops over Gr's entries and the statistic written out (population 2σ, as the lane
    /// map's filtered 2σ).
    fn expected(m: &ControlModel, y: &[f64], valid: &[bool], u: &[f64], w: &[f64]) -> f64 {
        let gr = m.gr();
        let y_ss: Vec<f64> = (0..m.lanes)
            .filter(|&l| valid[l])
            .map(|l| {
                y[l] + (0..m.zones)
                    .map(|j| m.kp * gr[(l, j)] * (u[j] - w[j]))
                    .sum::<f64>()
            })
            .collect();
        let n = y_ss.len() as f64;
        let mean = y_ss.iter().sum::<f64>() / n;
        2.0 * (y_ss.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
    }

    /// From rest at `u0` the model input the profile shows is `u0` for the first `delay`
    /// traverses (both controllers' models delay by d = 2): two steps, each predicted as
    /// `y + kp·Gr·(u_ss − u0)`, that is `kp·Gr·u_ss + d̂` with `d̂ = y − kp·Gr·u0`.
    fn check_two_steps(ctrl: &mut dyn CdController, name: &str) {
        let m = model();
        let (n, lanes) = (m.zones, m.lanes);
        let mut roles = vec![ZoneState::Auto; n];
        roles[0] = ZoneState::Edge;
        roles[n - 1] = ZoneState::Edge;
        let u0: Vec<f64> = (0..n)
            .map(|j| 50.0 + 0.5 * (j as f64 / 3.0).sin())
            .collect();
        ctrl.reset_to(&u0);
        assert_eq!(
            ctrl.predicted_two_sigma_pct(),
            None,
            "{name}: before a step"
        );
        let (y, valid) = profile(lanes);
        let mut applied = u0.clone();
        for step in 1..=2 {
            let mut out = vec![0.0; n];
            let input = ControlInput {
                lane_profile_pct: &y,
                lane_valid: &valid,
                applied_pct: &applied,
                roles: &roles,
            };
            assert_eq!(ctrl.step(&input, &mut out), StepStatus::Updated, "{name}");
            let got = ctrl.predicted_two_sigma_pct().expect("a prediction");
            let want = expected(&m, &y, &valid, &out, &u0);
            assert!(
                (got - want).abs() < 1e-9 * want.max(1.0),
                "{name} step {step}: predicted {got}, independently {want}"
            );
            // The controller moved: the prediction is not merely the measured profile's 2σ.
            let measured = expected(&m, &y, &valid, &u0, &u0);
            assert!((got - measured).abs() > 1e-3, "{name}: {got} vs {measured}");
            applied = out;
        }
        // A held step (too few valid lanes) predicts nothing; a reset forgets it too.
        let none = vec![false; lanes];
        let mut out = vec![0.0; n];
        let input = ControlInput {
            lane_profile_pct: &y,
            lane_valid: &none,
            applied_pct: &applied,
            roles: &roles,
        };
        assert!(matches!(ctrl.step(&input, &mut out), StepStatus::Held(_)));
        assert_eq!(ctrl.predicted_two_sigma_pct(), None, "{name}: held");
    }

    #[test]
    fn predicted_two_sigma_is_that_of_kp_gr_u_ss_plus_the_disturbance_estimate() {
        check_two_steps(&mut imc(), "imc");
        check_two_steps(&mut industrial(), "industrial");
    }

    /// On the nominal plant (the controller's own model) with a constant disturbance, the
    /// prediction comes true: once settled it equals the measured profile's 2σ.
    #[test]
    fn on_the_nominal_plant_the_settled_prediction_is_the_measured_two_sigma() {
        let m = model();
        let (n, lanes, d) = (m.zones, m.lanes, m.delay);
        let kp_gr = m.gr() * m.kp;
        let (dist, valid) = profile(lanes);
        let dist: Vec<f64> = dist
            .iter()
            .map(|v| if v.is_finite() { *v } else { 0.0 })
            .collect();
        let roles = vec![ZoneState::Auto; n];
        for (ctrl, name) in [
            (&mut imc() as &mut dyn CdController, "imc"),
            (&mut industrial(), "industrial"),
        ] {
            let mut w = DVector::from_element(n, 50.0);
            let mut sent: Vec<Vec<f64>> = vec![vec![50.0; n]; d + 1];
            ctrl.reset_to(&sent[0]);
            let mut first = None;
            for _ in 0..150 {
                // w(t) = α w(t−1) + (1−α) u(t−d); y = kp Gr w + d.
                let delayed = DVector::from_column_slice(&sent[d]);
                w = &w * m.alpha + delayed * (1.0 - m.alpha);
                let y: Vec<f64> = (&kp_gr * &w)
                    .iter()
                    .zip(&dist)
                    .map(|(a, b)| a + b)
                    .collect();
                let mut out = vec![0.0; n];
                let input = ControlInput {
                    lane_profile_pct: &y,
                    lane_valid: &valid,
                    applied_pct: &sent[0],
                    roles: &roles,
                };
                assert_eq!(ctrl.step(&input, &mut out), StepStatus::Updated, "{name}");
                first.get_or_insert(two_sigma_and_range(&y, &valid).0);
                sent.pop();
                sent.insert(0, out);
            }
            let delayed = DVector::from_column_slice(&sent[d]);
            let w = &w * m.alpha + delayed * (1.0 - m.alpha);
            let y: Vec<f64> = (&kp_gr * &w)
                .iter()
                .zip(&dist)
                .map(|(a, b)| a + b)
                .collect();
            let measured = two_sigma_and_range(&y, &valid).0;
            let predicted = ctrl.predicted_two_sigma_pct().unwrap();
            assert!(
                (predicted - measured).abs() < 0.02 * measured + 1e-3,
                "{name}: predicted {predicted}, settled measured {measured}"
            );
            assert!(measured < first.unwrap(), "{name}: the loop reduced the 2σ");
        }
    }
}
