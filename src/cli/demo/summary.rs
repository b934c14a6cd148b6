//! The demo's figures: CD 2σ of the plant's true profile over the controlled lanes, open loop
//! and at steady state, against the least-squares optimum under the same constraints.

use std::path::Path;

use anyhow::{Context, bail};
use filmcd::config::RuntimeConfig;
use filmcd::shm::Stats;
use filmcd_core::control::{
    ControlModel, ImcTuning, ZoneState, controlled_lanes, optimal_setpoints,
    optimal_setpoints_for_response, two_sigma,
};
use filmcd_core::response::SpatialResponse;
use filmcd_core::truth::{TrueResponse, TruthHeader, TruthRecord};
use serde::Serialize;

use super::DemoArgs;
use super::setpoints::{SetpointFigures, SetpointLog};

#[derive(Debug, Serialize)]
pub struct Summary {
    pub controller: String,
    pub zones: usize,
    pub lanes: usize,
    pub open_loop_2sigma_pct: f64,
    pub closed_loop_2sigma_pct: f64,
    pub optimal_2sigma_pct: f64,
    pub traverses_to_half: Option<u64>,
    pub overruns: u64,
    pub start_latency_p99_us: f64,
    pub measured_open_loop_2sigma_pct: f64,
    pub measured_closed_loop_2sigma_pct: f64,
    pub traverses: u64,
    /// Plant width and gain off the controllers' model, %.
    pub plant_mismatch_pct: f64,
    /// Start of the steady-state window and of the settled period, process s.
    pub steady_from_s: f64,
    pub settled_from_s: f64,
    pub operating_mean_pct: f64,
    /// Whose response the optimum is computed with: `plant` (the plant's own from its truth
    /// log: the closed form of the die-response line, or the first-principles line's response
    /// measured on itself) or `controller` (the controllers' model, where the log has none).
    pub optimum_model: &'static str,
    /// Where the plant measured its response: the optimum with the controllers' model instead,
    /// over the same lanes, for comparison (what the model error alone moves the yardstick by).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub optimal_2sigma_controller_model_pct: Option<f64>,
    /// Where the run's web HMI was served.
    pub hmi_url: Option<String>,
    /// How far the plant fell behind wall time (none in lockstep, where it owns time).
    pub plant_timing: Option<filmcd_core::truth::PlantTiming>,
    /// The controller step's check against its deadline at the run's time scale (none in
    /// lockstep, where no deadline applies).
    pub controller_step: Option<super::deadline::StepCheck>,
    /// The run's historian database, and the traverses it kept.
    pub history_db: Option<String>,
    pub history_traverses: Option<u64>,
    /// Every alarm raised in the run (name, zone, process times raised and cleared).
    pub alarms: Vec<super::alarms::AlarmRun>,
    #[serde(flatten)]
    pub setpoint_figures: Option<SetpointFigures>,
    /// Each `--switch`: how the true profile and the setpoints took it.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub switches: Vec<SwitchFigures>,
    /// With `--line-signals`: the line's state from the start and each change (process s).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub line_states: Vec<LineStateAt>,
    /// Each `--recipe`, and what the writer answered.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub recipe_loads: Vec<RecipeLoad>,
    #[serde(skip)]
    pub open_traverses: u64,
    #[serde(skip)]
    pub setpoints: SetpointLog,
    #[serde(skip)]
    steady_from: Option<f64>,
    #[serde(skip)]
    measured: Vec<(bool, f64)>,
    #[serde(skip)]
    controller_model: ControlModel,
    #[serde(skip)]
    roles: Vec<ZoneState>,
    #[serde(skip)]
    imc: ImcTuning,
}

/// The line's state from a process time on.
#[derive(Debug, Clone, Serialize)]
pub struct LineStateAt {
    pub at_s: f64,
    pub state: &'static str,
}

/// A recipe loaded during the run (`--recipe`).
#[derive(Debug, Clone, Serialize)]
pub struct RecipeLoad {
    /// Process time of the load command, s.
    pub at_s: f64,
    pub recipe: String,
    #[serde(skip)]
    pub command_id: u64,
    /// The writer's answer: 0 applied, else its refusal code; `None` if none was seen.
    pub status: Option<u32>,
}

/// A controller switch during the run, judged on the plant's truth.
#[derive(Debug, Clone, Serialize)]
pub struct SwitchFigures {
    /// Process time of the switch command, s.
    pub at_s: f64,
    pub controller: &'static str,
    /// Mean true CD 2σ over the controlled lanes in the [`SWITCH_WINDOW_S`] before the switch.
    pub two_sigma_before_pct: f64,
    /// Largest true CD 2σ from the switch to the next (or the end), and its mean over the last
    /// [`SWITCH_WINDOW_S`] of that period.
    pub two_sigma_after_max_pct: f64,
    pub two_sigma_after_pct: f64,
    /// Largest change of one zone's target between consecutive control steps from the switch
    /// to the next (the first step against the last one before the switch), %.
    pub step_move_max_pct: f64,
}

/// The window a switch's before and after figures are averaged over, process s.
pub const SWITCH_WINDOW_S: f64 = 120.0;

/// The steady-state response the optimum is computed with.
enum OptimumResponse {
    /// kp·Gr of a model (the die-response line's closed form, or the controllers' model).
    Model(ControlModel),
    /// The plant's measured response (lanes × zones, % of mean per %), and the model whose
    /// zone centres (the response's peaks) assign lanes to zones.
    Measured {
        matrix: nalgebra::DMatrix<f64>,
        owner: ControlModel,
    },
}

impl OptimumResponse {
    /// The model that says which lanes each zone owns (for the controlled-lane mask).
    fn lanes_model(&self) -> &ControlModel {
        match self {
            Self::Model(m) => m,
            Self::Measured { owner, .. } => owner,
        }
    }
}

/// Process time, s, and the true lane profile, % off the mean, of one truth record.
type TrueProfile = (f64, Vec<f64>);

/// The plant's truth log: its header, checked against the runtime's size, and its records.
/// Errors name the file and the line.
fn read_truth(
    truth: &Path,
    zones: usize,
    lanes: usize,
) -> anyhow::Result<(TruthHeader, Vec<TrueProfile>)> {
    let file = truth.display();
    let text = std::fs::read_to_string(truth).with_context(|| format!("reading {file}"))?;
    let mut lines = text.lines();
    let head: TruthHeader = serde_json::from_str(lines.next().unwrap_or_default())
        .with_context(|| format!("{file}: line 1: not a truth log header"))?;
    head.validate().with_context(|| format!("{file}: line 1"))?;
    if (head.zones, head.lanes) != (zones, lanes) {
        bail!(
            "{file}: line 1: the plant has {} zones × {} lanes, the runtime {zones} × {lanes}",
            head.zones,
            head.lanes,
        );
    }
    let records = lines
        .enumerate()
        .map(|(i, l)| {
            let r: TruthRecord = serde_json::from_str(l)
                .with_context(|| format!("{file}: line {}: not a truth record", i + 2))?;
            Ok((r.t_s, r.lane_pct.into_owned()))
        })
        .collect::<anyhow::Result<_>>()?;
    Ok((head, records))
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { f64::NAN } else { s / n as f64 }
}

impl Summary {
    pub fn new(a: &DemoArgs, cfg: &RuntimeConfig) -> Self {
        let n = cfg.zones;
        let edge = cfg.control.edge_zones;
        let roles = (0..n)
            .map(|z| {
                if z < edge || z + edge >= n {
                    ZoneState::Edge
                } else {
                    ZoneState::Auto
                }
            })
            .collect();
        Self {
            controller: a.controller.clone(),
            zones: n,
            lanes: cfg.lanes,
            open_loop_2sigma_pct: f64::NAN,
            closed_loop_2sigma_pct: f64::NAN,
            optimal_2sigma_pct: f64::NAN,
            traverses_to_half: None,
            overruns: 0,
            start_latency_p99_us: 0.0,
            measured_open_loop_2sigma_pct: f64::NAN,
            measured_closed_loop_2sigma_pct: f64::NAN,
            traverses: 0,
            plant_mismatch_pct: a.plant_mismatch,
            steady_from_s: f64::NAN,
            settled_from_s: f64::NAN,
            operating_mean_pct: cfg.control.imc.operating_mean_pct,
            optimum_model: "",
            optimal_2sigma_controller_model_pct: None,
            hmi_url: None,
            plant_timing: None,
            controller_step: None,
            history_db: None,
            history_traverses: None,
            alarms: Vec::new(),
            setpoint_figures: None,
            switches: Vec::new(),
            recipe_loads: Vec::new(),
            line_states: Vec::new(),
            open_traverses: 0,
            setpoints: SetpointLog::default(),
            steady_from: a.steady_from,
            measured: Vec::new(),
            controller_model: cfg.control.model.clone(),
            roles,
            imc: ImcTuning {
                max_move_pct: None,
                ..cfg.control.imc
            },
        }
    }

    /// A switch command sent at process time `t_s` (figures filled in by `finish`).
    /// Keeps the line's state when it changes (only with line signals).
    pub fn on_line_state(&mut self, t_s: f64, w: &filmcd::shm::WriterStatus) {
        if w.line_signals == 0 {
            return;
        }
        let Some(state) = filmcd_core::line_state::LineState::from_code(w.line_state) else {
            return;
        };
        if self
            .line_states
            .last()
            .is_none_or(|l| l.state != state.name())
        {
            self.line_states.push(LineStateAt {
                at_s: t_s,
                state: state.name(),
            });
        }
    }

    /// The writer's answer to its last command, matched to a recipe load.
    pub fn on_command_status(&mut self, id: u64, status: u32) {
        if let Some(l) = self.recipe_loads.iter_mut().find(|l| l.command_id == id) {
            l.status.get_or_insert(status);
        }
    }

    pub fn on_switch(&mut self, t_s: f64, kind: filmcd_core::control::ControllerKind) {
        self.switches.push(SwitchFigures {
            at_s: t_s,
            controller: kind.name(),
            two_sigma_before_pct: f64::NAN,
            two_sigma_after_max_pct: f64::NAN,
            two_sigma_after_pct: f64::NAN,
            step_move_max_pct: f64::NAN,
        });
    }

    pub fn on_traverse(&mut self, _traverse: u64, valid: bool, raw_2sigma: f64, closed: bool) {
        self.traverses += 1;
        if valid && !closed {
            self.open_traverses += 1;
        }
        if valid {
            self.measured.push((closed, raw_2sigma));
        }
    }

    pub fn finish(
        mut self,
        truth: &Path,
        closed_at: Option<f64>,
        stats: &Stats,
    ) -> anyhow::Result<Self> {
        self.overruns = stats.overruns;
        self.start_latency_p99_us = stats.cycle_start_latency.p99_us;
        let (head, records) = read_truth(truth, self.zones, self.lanes)?;
        let (optimum, from) = self.optimum_model(&head.response);
        self.optimum_model = from;
        let model = optimum.lanes_model().clone();
        let mut mask = vec![false; self.lanes];
        controlled_lanes(&model, &self.roles, &mut mask);
        let series: Vec<(f64, f64)> = records
            .iter()
            .filter_map(|(t, p)| Some((*t, two_sigma(p, &mask)?)))
            .collect();
        let close = closed_at.unwrap_or(f64::INFINITY);
        let t_end = series.last().map_or(0.0, |x| x.0);
        let t_start = self.steady_from.unwrap_or(close + 0.8 * (t_end - close));
        let settled = t_start.min(close + 0.5 * (t_end - close));
        self.steady_from_s = t_start;
        self.settled_from_s = settled;
        let auto: Vec<bool> = self.roles.iter().map(|r| !r.is_held()).collect();
        self.setpoint_figures = Some(self.setpoints.figures(
            &auto,
            self.operating_mean_pct,
            settled,
        ));
        let ends: Vec<f64> = self
            .switches
            .iter()
            .skip(1)
            .map(|w| w.at_s)
            .chain([f64::INFINITY])
            .collect();
        for (w, end) in self.switches.iter_mut().zip(ends) {
            let within = |from: f64, to: f64| {
                series
                    .iter()
                    .filter(move |x| x.0 >= from && x.0 < to)
                    .map(|x| x.1)
            };
            w.two_sigma_before_pct = mean(within(w.at_s - SWITCH_WINDOW_S, w.at_s));
            w.two_sigma_after_max_pct = within(w.at_s, end).fold(f64::NAN, f64::max);
            let last = end.min(t_end + 1.0);
            w.two_sigma_after_pct = mean(within(last - SWITCH_WINDOW_S, last));
            w.step_move_max_pct = self.setpoints.max_move(w.at_s, end);
        }
        self.open_loop_2sigma_pct = mean(series.iter().filter(|x| x.0 < close).map(|x| x.1));
        self.closed_loop_2sigma_pct = mean(series.iter().filter(|x| x.0 >= t_start).map(|x| x.1));
        self.optimal_2sigma_pct =
            self.optimum(&optimum, head.reference_pct, &head.disturbance_pct, &mask)?;
        if let OptimumResponse::Measured { .. } = optimum {
            let controllers = OptimumResponse::Model(self.controller_model.clone());
            self.optimal_2sigma_controller_model_pct = Some(self.optimum(
                &controllers,
                head.reference_pct,
                &head.disturbance_pct,
                &mask,
            )?);
        }
        let open_measured = mean(self.measured.iter().filter(|m| !m.0).map(|m| m.1));
        self.measured_open_loop_2sigma_pct = open_measured;
        let closed: Vec<f64> = self.measured.iter().filter(|m| m.0).map(|m| m.1).collect();
        let tail = closed.len() - closed.len() * 4 / 5;
        self.measured_closed_loop_2sigma_pct = mean(
            closed[closed.len() - tail.min(closed.len())..]
                .iter()
                .copied(),
        );
        self.traverses_to_half = closed
            .iter()
            .position(|&x| x <= open_measured / 2.0)
            .map(|i| i as u64 + 1);
        Ok(self)
    }

    /// The response the optimum is taken with, and whose it is: the plant's own where its truth
    /// log gives one (in closed form, or measured on the first-principles line); else the
    /// controllers' model, against the plant's settled disturbance.
    fn optimum_model(&self, response: &TrueResponse) -> (OptimumResponse, &'static str) {
        match response {
            TrueResponse::DieResponse {
                kp,
                sigma2,
                lanes_per_zone,
                centre_offset,
                zone_centres,
            } => {
                let line = SpatialResponse {
                    zones: self.zones,
                    lanes: self.lanes,
                    lanes_per_zone: *lanes_per_zone,
                    sigma2: *sigma2,
                    centre_offset: *centre_offset,
                };
                // Centres on the straight line (no neck-in) are given as the line, as the
                // controllers' model gives them, so both assign the lanes to zones alike.
                let bent = zone_centres
                    .iter()
                    .enumerate()
                    .any(|(n, &c)| c != line.centre_lane(n));
                let model = ControlModel {
                    zones: self.zones,
                    lanes: self.lanes,
                    kp: *kp,
                    sigma2: *sigma2,
                    lanes_per_zone: *lanes_per_zone,
                    centre_offset: *centre_offset,
                    // The optimum is a steady state: the dynamics do not enter it.
                    alpha: 0.5,
                    delay: 1,
                    zone_centres: bent.then(|| zone_centres.clone()),
                };
                (OptimumResponse::Model(model), "plant")
            }
            TrueResponse::SteadyState {
                gain, zone_centres, ..
            } => {
                let matrix = nalgebra::DMatrix::from_fn(self.lanes, self.zones, |l, j| gain[j][l]);
                // Lanes belong to the zone whose measured response peaks nearest.
                let owner = ControlModel {
                    zone_centres: Some(zone_centres.clone()),
                    ..self.controller_model.clone()
                };
                (OptimumResponse::Measured { matrix, owner }, "plant")
            }
            TrueResponse::NoClosedForm => (
                OptimumResponse::Model(self.controller_model.clone()),
                "controller",
            ),
        }
    }

    /// Best reachable 2σ: min over u of ‖d + R·(u − u_ref)‖ under the IMC's constraints, with R
    /// kp·Gr of a model or the plant's measured response.
    fn optimum(
        &self,
        response: &OptimumResponse,
        reference_pct: f64,
        d: &[f64],
        mask: &[bool],
    ) -> anyhow::Result<f64> {
        let n = self.zones;
        let held = vec![reference_pct; n];
        let valid = vec![true; self.lanes];
        let mut u = vec![0.0; n];
        let p: Vec<f64> = match response {
            OptimumResponse::Model(model) => {
                let gr = model.gr();
                let reference = nalgebra::DVector::from_element(n, reference_pct);
                let shift = &gr * reference * model.kp;
                let dd: Vec<f64> = d.iter().zip(shift.iter()).map(|(a, b)| a - b).collect();
                optimal_setpoints(model, &self.imc, &self.roles, &held, &dd, &valid, &mut u)
                    .map_err(|e| anyhow::anyhow!("optimum: {e}"))?;
                let y = &gr * nalgebra::DVector::from_vec(u) * model.kp;
                y.iter().zip(&dd).map(|(a, b)| a + b).collect()
            }
            OptimumResponse::Measured { matrix, owner } => {
                optimal_setpoints_for_response(
                    matrix,
                    reference_pct,
                    owner,
                    &self.imc,
                    &self.roles,
                    &held,
                    d,
                    &valid,
                    &mut u,
                )
                .map_err(|e| anyhow::anyhow!("optimum: {e}"))?;
                let du = nalgebra::DVector::from_iterator(n, u.iter().map(|x| x - reference_pct));
                let y = matrix * du;
                y.iter().zip(d).map(|(a, b)| a + b).collect()
            }
        };
        two_sigma(&p, mask).context("no controlled lanes")
    }

    pub fn print(&self) {
        println!();
        println!("controller            {}", self.controller);
        println!("zones / lanes         {} / {}", self.zones, self.lanes);
        println!(
            "open-loop CD 2σ       {:.3} %   (measured {:.3} %)",
            self.open_loop_2sigma_pct, self.measured_open_loop_2sigma_pct
        );
        println!(
            "closed-loop CD 2σ     {:.3} %   (measured {:.3} %)",
            self.closed_loop_2sigma_pct, self.measured_closed_loop_2sigma_pct
        );
        let with = match self.optimum_model {
            "plant" => "the plant's own response",
            _ => "the controllers' model",
        };
        println!(
            "optimal CD 2σ         {:.3} %   (with {with})",
            self.optimal_2sigma_pct
        );
        if let Some(c) = self.optimal_2sigma_controller_model_pct {
            println!("                      {c:.3} %   (with the controllers' model)");
        }
        match self.traverses_to_half {
            Some(t) => println!("traverses to halve    {t}"),
            None => println!("traverses to halve    not reached"),
        }
        if let Some(f) = &self.setpoint_figures {
            println!(
                "setpoints sent        {:.2} … {:.2} %, mean off by ≤ {:.4} %, bound hits ≤ {} per zone",
                f.setpoint_min_pct, f.setpoint_max_pct, f.mean_deviation_max_pct, f.bound_hits_max
            );
        }
        for w in &self.switches {
            println!(
                "switch to {:<11} at {:.0} s: true CD 2σ {:.3} % before, ≤ {:.3} % after ({:.3} % at the end), largest step {:.2} %",
                w.controller,
                w.at_s,
                w.two_sigma_before_pct,
                w.two_sigma_after_max_pct,
                w.two_sigma_after_pct,
                w.step_move_max_pct
            );
        }
        match &self.plant_timing {
            Some(t) if t.fell_behind() => println!(
                "plant vs wall time    FELL BEHIND: {} of {} ticks late, by up to {:.0} ms (lower --time-scale)",
                t.late_ticks, t.ticks, t.max_lag_ms
            ),
            Some(t) => println!(
                "plant vs wall time    kept (largest lag {:.1} ms)",
                t.max_lag_ms
            ),
            None => {}
        }
        println!("overruns              {}", self.overruns);
        println!("start latency p99     {:.1} µs", self.start_latency_p99_us);
        if let Some(db) = &self.history_db {
            match self.history_traverses {
                Some(n) => println!("history               {db} ({n} traverses)"),
                None => println!("history               {db} (unreadable)"),
            }
        }
        for r in &self.alarms {
            let zone = r.zone.map_or(String::new(), |z| format!(" zone {z}"));
            let cleared = r
                .cleared_s
                .map_or("active at the end".into(), |t| format!("cleared {t:.0} s"));
            println!(
                "alarm                 {}{zone}: raised {:.0} s ({}), {cleared}",
                r.name, r.raised_s, r.raised_as
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use filmcd_core::truth::TRUTH_VERSION;

    fn header() -> TruthHeader {
        TruthHeader {
            version: TRUTH_VERSION,
            zones: 2,
            lanes: 4,
            reference_pct: 50.0,
            disturbance_pct: vec![0.5, -0.5, 0.0, 0.0],
            response: TrueResponse::NoClosedForm,
        }
    }

    /// Reads `text` as a truth log of 2 zones × 4 lanes; the error as the demo prints it.
    fn read(name: &str, text: &str, zones: usize) -> Result<(TruthHeader, usize), String> {
        let path = std::env::temp_dir().join(format!("filmcd-truth-{}-{name}", std::process::id()));
        std::fs::write(&path, text).unwrap();
        let got = read_truth(&path, zones, 4)
            .map(|(h, records)| (h, records.len()))
            .map_err(|e| format!("{e:#}").replace(&path.display().to_string(), "FILE"));
        let _ = std::fs::remove_file(&path);
        got
    }

    #[test]
    fn truth_log_faults_name_the_file_the_line_and_the_key() {
        let h = serde_json::to_string(&header()).unwrap();
        let rec = r#"{"t_s":1.0,"lane_pct":[0.1,-0.1,0.0,0.0],"applied_pct":[50.0,50.0]}"#;
        let log = format!("{h}\n{rec}\n{rec}\n");
        assert_eq!(read("ok", &log, 2), Ok((header(), 2)));
        assert_eq!(
            read("size", &log, 3).unwrap_err(),
            "FILE: line 1: the plant has 2 zones × 4 lanes, the runtime 3 × 4"
        );
        let torn = format!("{h}\n{rec}\n{{\"t_s\":2.0}}\n");
        let e = read("record", &torn, 2).unwrap_err();
        assert!(
            e.starts_with("FILE: line 3: not a truth record: missing field"),
            "{e}"
        );
        let short = TruthHeader {
            disturbance_pct: vec![0.0; 3],
            ..header()
        };
        let e = read("header", &serde_json::to_string(&short).unwrap(), 2).unwrap_err();
        assert_eq!(e, "FILE: line 1: disturbance_pct: expected 4 values, got 3");
        let e = read("empty", "", 2).unwrap_err();
        assert!(e.starts_with("FILE: line 1: not a truth log header"), "{e}");
    }
}
