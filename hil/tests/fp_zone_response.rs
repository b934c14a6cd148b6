//! The first-principles line's zone response as the runtime's controllers see it: bump tests
//! (thesis §4.2.1, Eq. 4.1–4.4) through the scanning gauge emulator and the runtime's lane map
//! with the shipped configs (runtime-config/plant-fp-sc1.toml, runtime-config/line.toml), fitted
//! by `filmcd_core::ident::bump`. The shipped controller model runtime-config/model-fp-sc1.toml
//! is generated from it:
//!
//! `cargo test -p filmcd-plant --test fp_zone_response -- --ignored --nocapture`
//!
//! and `shipped_fp_model_matches_the_measured_zone_response` checks it still matches the plant.
//!
//! Every seventh zone is stepped +10 % at once (35 lanes apart, ≈ 15 σ of the response), from
//! the settled reference state; each zone is fitted on the 35-lane window around it, so gain,
//! width, centre, pole and delay come out per zone — the neck-in and the sideways draw make
//! them vary towards the edges.

use filmcd_core::ident::bump::{Alignment, BumpExperiment, BumpSettings, ZoneBump, fit_bump};
use filmcd_core::lanemap::{LaneMapConfig, LaneMapConfigRaw, LaneMapper, PushOutcome};
use filmcd_core::wire::gauge::GaugeSample;
use filmcd_plant::config::{LineModelConfig, PlantConfig};
use filmcd_plant::gauge::{GaugeEmulator, GaugeEmulatorConfig, GaugeEmulatorConfigRaw};
use filmcd_plant::line::LineModel;
use filmcd_plant::line::fp::FirstPrinciplesLine;
use nalgebra::DMatrix;

const ZONES: usize = 49;
const LANES: usize = 245;
const STRIDE: usize = 7;
const STEP_PCT: f64 = 10.0;
const BASELINE: usize = 4;
const AFTER: usize = 30;
/// Process step of the rig, s (the plant process ticks 10 ms × a time scale of ~15).
const DT_S: f64 = 0.1;

fn config_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../runtime-config")
}

fn table(file: &str) -> toml::Table {
    let text = std::fs::read_to_string(config_dir().join(file)).unwrap();
    text.parse().unwrap()
}

/// Plant line, heater outputs, gauge and lane map, as the demo wires them (no gauge noise: the
/// bump fit wants the deterministic response).
#[derive(Clone)]
struct Rig {
    line: FirstPrinciplesLine,
    gauge: GaugeEmulator,
    mapper: LaneMapper,
    applied: Vec<f64>,
    rate_pct_s: f64,
    tau_s: f64,
    samples: Vec<GaugeSample>,
}

impl Rig {
    fn new(plant_file: &str) -> Self {
        let mut plant = table(plant_file);
        let line_t = plant["line"].as_table_mut().unwrap();
        line_t.insert("zones".into(), (ZONES as i64).into());
        line_t.insert("lanes".into(), (LANES as i64).into());
        let cfg = PlantConfig::parse(&toml::to_string(&plant).unwrap(), plant_file).unwrap();
        let LineModelConfig::FirstPrinciples {
            params,
            lip_error_pct,
            seed,
        } = cfg.line.model.clone()
        else {
            panic!("{plant_file} must select the first-principles line");
        };
        let line = FirstPrinciplesLine::new(params, lip_error_pct, seed).unwrap();
        let mut g = cfg.gauge.clone();
        g.remove("send_to");
        let mut graw: GaugeEmulatorConfigRaw = g.try_into().unwrap();
        graw.noise_2sigma_pct = 0.0;
        let gauge = GaugeEmulator::new(&GaugeEmulatorConfig::from_raw(&graw).unwrap(), 1);
        let mut lm: LaneMapConfigRaw = table("line.toml")["lanemap"].clone().try_into().unwrap();
        lm.lanes = LANES;
        lm.zones = ZONES;
        let mapper = LaneMapper::new(&LaneMapConfig::from_raw(&lm).unwrap());
        let can = &cfg.can;
        Self {
            line,
            gauge,
            mapper,
            applied: vec![50.0; ZONES],
            rate_pct_s: can["rate_limit_pct_per_s"].as_float().unwrap(),
            tau_s: can["output_tau_s"].as_float().unwrap(),
            samples: Vec::new(),
        }
    }

    /// Run until `n` more valid traverses are mapped with the heaters commanded to `target`
    /// (rate limit, then first-order output, like the plant's heater nodes); returns their
    /// filtered lane profiles (the controllers' input).
    fn traverses(&mut self, target: &[f64], n: usize) -> Vec<Vec<f64>> {
        let mut out = Vec::new();
        let keep = (-DT_S / self.tau_s).exp();
        let mut commanded = self.applied.clone();
        while out.len() < n {
            for (c, t) in commanded.iter_mut().zip(target) {
                *c += (t - *c).clamp(-self.rate_pct_s * DT_S, self.rate_pct_s * DT_S);
            }
            for (a, c) in self.applied.iter_mut().zip(&commanded) {
                *a = c + (*a - c) * keep;
            }
            self.line.step(DT_S, &self.applied).unwrap();
            self.samples.clear();
            self.gauge
                .advance(self.line.time_s(), &self.line, &mut self.samples);
            for s in &self.samples {
                if self.mapper.push(s) == PushOutcome::Completed && self.mapper.profile().is_valid()
                {
                    out.push(self.mapper.profile().lane_pct.clone());
                }
            }
        }
        out
    }
}

/// Fitted response of one zone, in the lane map's lanes and traverses.
#[derive(Debug, Clone, Copy)]
struct ZoneFit {
    gain: f64,
    sigma2: f64,
    centre: f64,
    alpha: f64,
    delay: usize,
}

fn nominal_centre(zone: usize) -> f64 {
    5.0 * (zone as f64 + 1.0) - 2.0 - 1.0
}

/// Bump every zone (in groups of every seventh) and fit each on its own 35-lane window.
fn measure(plant_file: &str) -> Vec<ZoneFit> {
    let mut rest = Rig::new(plant_file);
    let reference = vec![50.0; ZONES];
    rest.traverses(&reference, 6);
    let mut fits = vec![None; ZONES];
    for group in 0..STRIDE {
        let mut rig = rest.clone();
        let mut target = reference.clone();
        let zones: Vec<usize> = (group..ZONES).step_by(STRIDE).collect();
        zones.iter().for_each(|&z| target[z] += STEP_PCT);
        let mut profiles = rig.traverses(&reference, BASELINE);
        profiles.extend(rig.traverses(&target, AFTER));
        for &z in &zones {
            let c = nominal_centre(z);
            let lo = (c - 17.0).max(0.0) as usize;
            let hi = ((c + 18.0) as usize).min(LANES);
            let window = DMatrix::from_fn(hi - lo, profiles.len(), |m, t| profiles[t][lo + m]);
            let exp = BumpExperiment {
                profiles: window,
                bump_start: BASELINE,
                bumps: vec![ZoneBump {
                    zone: z,
                    step: STEP_PCT,
                    nominal_centre: c - lo as f64,
                }],
            };
            let settings = BumpSettings {
                search_half_width: 8.0,
                ..BumpSettings::default()
            };
            let fit = fit_bump(&exp, &settings).unwrap();
            let sigma2 = match fit.shape {
                filmcd_core::response::shape::Shape::Gaussian { sigma2, .. } => sigma2,
                other => panic!("asked for a Gaussian, got {other:?}"),
            };
            fits[z] = Some(ZoneFit {
                gain: fit.shape.gain(),
                sigma2,
                centre: fit.centres[0].1 + lo as f64,
                alpha: fit.dynamics.alpha,
                delay: fit.dynamics.delay,
            });
        }
    }
    fits.into_iter().map(Option::unwrap).collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// The controller model the fits give: median gain, width and dynamics of the zones inside the
/// edge zones, the least-squares centre line (lanes_per_zone, centre_offset of
/// `SpatialResponse::centre_lane`) and every zone's own centre for the lane map.
struct FpModel {
    kp: f64,
    sigma2: f64,
    lanes_per_zone: f64,
    centre_offset: f64,
    alpha: f64,
    delay: usize,
    centres: Vec<f64>,
}

fn model_of(fits: &[ZoneFit]) -> FpModel {
    let inner = &fits[1..ZONES - 1];
    let centres: Vec<(usize, f64)> = fits.iter().map(|f| f.centre).enumerate().collect();
    let line = Alignment::fit(&centres).unwrap();
    let delays: Vec<f64> = inner.iter().map(|f| f.delay as f64).collect();
    FpModel {
        kp: median(inner.iter().map(|f| f.gain).collect()),
        sigma2: median(inner.iter().map(|f| f.sigma2).collect()),
        lanes_per_zone: line.pitch,
        // centre_lane(0) = lanes_per_zone + centre_offset − 1 is the line's lane of zone 0.
        centre_offset: line.offset - line.pitch + 1.0,
        alpha: median(inner.iter().map(|f| f.alpha).collect()),
        delay: median(delays).round() as usize,
        // An edge zone's response is cut by the sheet edge, so its fitted centre is loose and
        // may fall just off the sheet; the lane map takes lanes on the sheet only.
        centres: fits
            .iter()
            .map(|f| f.centre.clamp(0.0, (LANES - 1) as f64))
            .collect(),
    }
}

fn model_file_text(preset: &str, m: &FpModel, fits: &[ZoneFit]) -> String {
    let mut t = format!(
        "# Controller model of the first-principles line, preset {} (plant-fp-{preset}.toml) at 49 zones x\n\
         # 245 lanes, as the runtime sees it: +10 % bump tests from the settled reference, through the\n\
         # gauge emulator and the lane map of line.toml, fitted by filmcd_core::ident::bump (thesis\n\
         # §4.2.1, Eq. 4.1-4.4); dynamics in traverses of the filtered lane profile.\n\
         # Generated by hil/tests/fp_zone_response.rs, do not edit; regenerate with\n\
         #   cargo test --workspace --test fp_zone_response -- --ignored --nocapture\n\
         # `filmcd demo --plant first-principles` overlays model-fp-sc1.toml's [control.model] and\n\
         # [lanemap] on line.toml; the grade recipes of runtime-config/recipes-fp/ name these files.\n\
         zones = 49\nlanes = 245\n\n[control.model]\n",
        preset.to_uppercase()
    );
    t += &format!(
        "kp = {:.4}\nsigma2 = {:.3}\nlanes_per_zone = {:.4}\ncentre_offset = {:.3}\nalpha = {:.3}\ndelay = {}\n\n",
        m.kp, m.sigma2, m.lanes_per_zone, m.centre_offset, m.alpha, m.delay
    );
    t += "[lanemap]\n# Measured centre lane of every zone (non-linear towards the edges).\nzone_centre_lanes = [\n";
    for row in m.centres.chunks(7) {
        let cells: Vec<String> = row.iter().map(|c| format!("{c:.2}")).collect();
        t += &format!("    {},\n", cells.join(", "));
    }
    t += "]\n\n# Per zone: gain (% per %), sigma2 (lanes^2), centre lane, pole, delay (traverses).\n";
    for (z, f) in fits.iter().enumerate() {
        t += &format!(
            "# zone {z:>2}: gain {:.4}  sigma2 {:.2}  centre {:7.2}  alpha {:.3}  delay {}\n",
            f.gain, f.sigma2, f.centre, f.alpha, f.delay
        );
    }
    t
}

const MODEL_FILE: &str = "model-fp-sc1.toml";

fn generate(preset: &str) {
    let fits = measure(&format!("plant-fp-{preset}.toml"));
    let text = model_file_text(preset, &model_of(&fits), &fits);
    std::fs::write(config_dir().join(format!("model-fp-{preset}.toml")), &text).unwrap();
    println!("{text}");
}

#[test]
#[ignore = "regenerates runtime-config/model-fp-sc1.toml (about 15 s)"]
fn generate_fp_model_file() {
    generate("sc1");
}

#[test]
#[ignore = "regenerates runtime-config/model-fp-sc2.toml (the SC2 grade's model, about 15 s)"]
fn generate_fp_sc2_model_file() {
    generate("sc2");
}

/// Guards the shipped model against plant changes: a fresh measurement must agree with it.
#[test]
fn shipped_fp_model_matches_the_measured_zone_response() {
    let shipped = table(MODEL_FILE);
    let model = shipped["control"]["model"].as_table().unwrap();
    let f = |k: &str| model[k].as_float().unwrap();
    let fits = measure("plant-fp-sc1.toml");
    let m = model_of(&fits);
    let close = |name: &str, got: f64, want: f64, tol: f64| {
        assert!(
            (got - want).abs() <= tol,
            "{name}: measured {got}, shipped {want} (regenerate {MODEL_FILE})"
        );
    };
    close("kp", m.kp, f("kp"), 0.05 * f("kp"));
    close("sigma2", m.sigma2, f("sigma2"), 0.1 * f("sigma2"));
    close(
        "lanes_per_zone",
        m.lanes_per_zone,
        f("lanes_per_zone"),
        0.01,
    );
    close("centre_offset", m.centre_offset, f("centre_offset"), 0.2);
    close("alpha", m.alpha, f("alpha"), 0.03);
    assert_eq!(m.delay as i64, model["delay"].as_integer().unwrap());
    let centres = shipped["lanemap"]["zone_centre_lanes"].as_array().unwrap();
    assert_eq!(centres.len(), ZONES);
    for (z, (c, want)) in m.centres.iter().zip(centres).enumerate() {
        close(
            &format!("zone {z} centre"),
            *c,
            want.as_float().unwrap(),
            0.3,
        );
    }
}

/// The plant's heater nodes must split the zones as the runtime's CAN writer does: with 5
/// zones per node against the runtime's 8, zones 30–48 never received a setpoint and the
/// first-principles demo diverged (true CD 2σ 1.1 % → 10 %).
#[test]
fn fp_presets_use_the_runtimes_heater_node_layout() {
    let runtime = table("line.toml");
    for file in ["plant-fp-sc1.toml", "plant-fp-sc2.toml"] {
        let plant = table(file);
        for key in ["zones_per_node", "first_node_id"] {
            assert_eq!(plant["can"][key], runtime["can"][key], "{file}: can.{key}");
        }
    }
}
