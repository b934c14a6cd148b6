//! `filmcd fdd design`: residual generators for the gauge and every bolt (thesis §6.1–6.4) on
//! a state-space model — an N4SID model file, or the controllers' model of a runtime config
//! realised in modal form — tuned by the method of inequalities (§6.2); with `--record`, the
//! thresholds from a fault-free recording for a false-alarm rate.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;
use filmcd::tasks::fdd::TraverseMonitor;
use filmcd_core::fdd::{
    DesignSettings, FalseAlarmSpec, FddDesign, Target, calibrate, design_lanes, design_modal,
};
use filmcd_core::model::{ModalModel, ModeSelection};
use filmcd_core::optim::GaSettings;

use super::{Failure, Traverse, load_config, recorded_traverses, target_name, write_file};

#[derive(Args, Debug)]
pub struct DesignArgs {
    /// State-space model file (`filmcd ident n4sid --out`); its modal form is used when it has
    /// one. Without it, the controllers' model of `--config` (Eq. 5.1) realised mode by mode.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Runtime config: the controllers' model (without `--model`) and how `--record` is
    /// replayed.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Design file to write (TOML).
    #[arg(long)]
    out: PathBuf,
    /// Fault-free recording (`filmcd run --record`) the thresholds are set from.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Line time per traverse, s, for the false-alarm rate (default: from the recording).
    #[arg(long)]
    traverse_s: Option<f64>,
    /// False alarms allowed per generator family (gauge, bolts) …
    #[arg(long, default_value_t = 1.0)]
    false_alarms: f64,
    /// … in this many hours of line time.
    #[arg(long, default_value_t = 24.0)]
    per_hours: f64,
    /// Parity window s in traverses (default: the shortest with a parity space).
    #[arg(long)]
    window: Option<usize>,
    /// Seed of the genetic search (generator g uses seed + g).
    #[arg(long, default_value_t = GaSettings::default().seed)]
    seed: u64,
}

/// Modes of the controllers' model kept in its realisation: every one the lanes can see.
const REALISED_MODES: ModeSelection = ModeSelection::RelativeGain(1e-3);

pub fn run(a: DesignArgs) -> Result<(), Failure> {
    let input = |s: String| Failure::Input(s);
    let cfg = a.config.as_deref().map(load_config).transpose()?;
    let settings = DesignSettings {
        window: a.window,
        ga: GaSettings {
            seed: a.seed,
            ..GaSettings::default()
        },
        ..DesignSettings::default()
    };
    let started = std::time::Instant::now();
    let (mut design, source) = match (&a.model, &cfg) {
        (Some(path), _) => {
            let m = filmcd::config::load_state_space(path).map_err(|e| input(e.to_string()))?;
            let targets = Target::all(m.model.inputs());
            let d = match &m.modal {
                Some(modal) => design_modal(modal, &targets, &settings),
                None => design_lanes(&m.model, &targets, &settings),
            }
            .map_err(|e| input(format!("{}: {e}", path.display())))?;
            (d, format!("--model {}", path.display()))
        }
        (None, Some(cfg)) => {
            let modal = realised(cfg)
                .map_err(|e| input(format!("{}: control.model: {e}", cfg.file.display())))?;
            let d = design_modal(&modal, &Target::all(cfg.zones), &settings)
                .map_err(|e| input(format!("{}: control.model: {e}", cfg.file.display())))?;
            (
                d,
                format!("--config {} (control.model)", cfg.file.display()),
            )
        }
        (None, None) => return Err(input("give --model or --config".into())),
    };
    println!(
        "designed {} generators (window s = {}, {} lanes × {} zones) in {:.2} s",
        design.generators().len(),
        design.window(),
        design.lanes(),
        design.zones(),
        started.elapsed().as_secs_f64()
    );
    let mut provenance = format!("# filmcd fdd design {source}");
    if let Some(rec) = &a.record {
        let Some(cfg) = &cfg else {
            return Err(input(
                "--record: give the --config it was recorded with".into(),
            ));
        };
        if (cfg.lanes, cfg.zones) != (design.lanes(), design.zones()) {
            return Err(input(format!(
                "--record: the line has {} lanes × {} zones, the model {} × {}",
                cfg.lanes,
                cfg.zones,
                design.lanes(),
                design.zones()
            )));
        }
        let traverses = recorded_traverses(cfg, rec)?;
        let period = cfg.scheduler.period.as_secs_f64();
        let traverse_s = match a.traverse_s {
            Some(t) => t,
            None => median_traverse_s(&traverses, period)
                .ok_or_else(|| input(format!("{}: fewer than two traverses", rec.display())))?,
        };
        let spec = FalseAlarmSpec {
            traverse_period_s: traverse_s,
            alarms: a.false_alarms,
            per_hours: a.per_hours,
        };
        let series = residuals(&design, &traverses);
        let mut thresholds = calibrate(&design, &series, &spec)
            .map_err(|e| input(format!("{}: {e}", rec.display())))?;
        let guarded = guard_tails(&mut thresholds, &series);
        if guarded > 0 {
            println!(
                "{guarded} generator(s) had fault-free residuals beyond the Gaussian limit: their limit is \
                 {TAIL_GUARD} × the largest fault-free |r - centre| instead"
            );
        }
        design
            .set_thresholds(&thresholds)
            .map_err(|e| Failure::Run(e.into()))?;
        println!(
            "thresholds from {} residuals per generator over {} traverses of {} ({traverse_s:.2} s per traverse, \
             at most {} false alarm(s) per family per {} h)",
            series.first().map_or(0, Vec::len),
            traverses.len(),
            rec.display(),
            a.false_alarms,
            a.per_hours
        );
        let _ = write!(
            provenance,
            " --record {} --traverse-s {traverse_s} --false-alarms {} --per-hours {}",
            rec.display(),
            a.false_alarms,
            a.per_hours
        );
    }
    report(&design);
    let body = toml::to_string(&design.to_file()).map_err(|e| Failure::Run(e.into()))?;
    write_file(&a.out, &format!("{provenance} --seed {}\n\n{body}", a.seed))?;
    // Read back through the runtime's own loader: what was written must load.
    filmcd::config::load_design(&a.out).map_err(|e| Failure::Run(e.into()))?;
    println!("wrote {}", a.out.display());
    Ok(())
}

/// The controllers' model in modal form about the operating point: Eq. 5.1 is a model of the
/// deviations from the automatic zones' operating mean (the IMC's `operating_mean_pct`), so
/// that is u₀. About zero, a uniform 50 % would read as a large input the film never shows,
/// and each residual's centre would move with the setpoints.
fn realised(
    cfg: &filmcd::config::RuntimeConfig,
) -> Result<ModalModel, filmcd_core::model::ModalError> {
    let m = ModalModel::realise(&cfg.control.model, REALISED_MODES)?;
    let u0 = nalgebra::DVector::from_element(cfg.zones, cfg.control.imc.operating_mean_pct);
    ModalModel::new(
        m.basis().clone(),
        m.modes().to_vec(),
        u0,
        m.output_offset().clone(),
    )
}

/// Each generator's fault-free residuals over the recorded traverses, by the runtime's rule.
fn residuals(design: &FddDesign, traverses: &[Traverse]) -> Vec<Vec<f64>> {
    let mut m = TraverseMonitor::new(design);
    let mut series = vec![Vec::new(); design.generators().len()];
    for t in traverses {
        if let Some(r) = m.take(t.profiles, &t.lane_pct, &t.applied_pct)
            && r.ready
        {
            for (s, g) in series.iter_mut().zip(&r.generators) {
                s.push(g.value);
            }
        }
    }
    series
}

/// A limit is never below this × the largest deviation of the fault-free record.
const TAIL_GUARD: f64 = 1.2;

/// The tail guard: where the record has heavier tails than the Gaussian model (`calibrate`)
/// assumes — the lane map's MD/CD separation and the plant's continuous dynamics leave
/// occasional large residuals that are not faults — a limit the record itself crosses would
/// alarm on fault-free operation. Such a limit is raised to `TAIL_GUARD` × the largest
/// fault-free deviation. Returns how many were raised.
fn guard_tails(thresholds: &mut [filmcd_core::fdd::Threshold], series: &[Vec<f64>]) -> usize {
    let mut raised = 0;
    for (t, r) in thresholds.iter_mut().zip(series) {
        let worst = r.iter().map(|v| (v - t.centre).abs()).fold(0.0, f64::max);
        if worst * TAIL_GUARD > t.limit {
            t.limit = worst * TAIL_GUARD;
            raised += 1;
        }
    }
    raised
}

/// The median line time between consecutive traverses, s.
fn median_traverse_s(traverses: &[Traverse], period_s: f64) -> Option<f64> {
    let mut d: Vec<u64> = traverses
        .windows(2)
        .filter(|w| w[1].profiles == w[0].profiles + 1)
        .map(|w| w[1].cycle - w[0].cycle)
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_unstable();
    Some(d[d.len() / 2] as f64 * period_s)
}

/// J₁, J₂, the bounds and Δ reached per generator (and the threshold, when set).
fn report(design: &FddDesign) {
    println!(
        "{:<10} {:>11} {:>11} {:>11} {:>11} {:>8} {:>11} {:>11}",
        "generator", "J1", "J2", "eps1", "eps2", "delta", "centre", "limit"
    );
    for g in design.generators() {
        let (c, l) = match g.threshold {
            Some(t) => (format!("{:.4e}", t.centre), format!("{:.4e}", t.limit)),
            None => ("-".into(), "-".into()),
        };
        println!(
            "{:<10} {:>11.4e} {:>11.4e} {:>11.4e} {:>11.4e} {:>8.4} {:>11} {:>11}",
            target_name(g.target),
            g.indices.j1,
            g.indices.j2,
            g.bounds.eps1,
            g.bounds.eps2,
            g.delta,
            c,
            l
        );
    }
}
