//! `filmcd design observer`: the observer-based controller's gains (thesis §5.2.1), designed
//! offline mode by mode on the controllers' Eq. 5.1 model and written as the observer file the
//! runtime loads from `[control.observer] design_file` (docs/observer.md).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Subcommand};
use filmcd::config::{RuntimeConfig, parse_toml};
use filmcd::runtime::observer::line_design_settings;
use filmcd_core::control::ControlModel;
use filmcd_core::control::observer::{DesignSettings, EigenRegion};
use filmcd_core::model::ControlModelFile;

#[derive(Args, Debug)]
pub struct DesignArgs {
    #[command(subcommand)]
    cmd: DesignCmd,
}

#[derive(Subcommand, Debug)]
enum DesignCmd {
    /// Design the observer gain of every spatial mode by eigenstructure assignment (a seeded
    /// genetic search against J₁, checked against the steady-state Kalman gain) and write the
    /// observer file.
    Observer(ObserverArgs),
}

#[derive(Args, Debug)]
pub struct ObserverArgs {
    /// Model file (`filmcd ident bump --out`): the controllers' model of Eq. 5.1, realised mode
    /// by mode. Its [ident] gives the line's size; without one, give --config.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Runtime config: the line's model as the runtime loads it (without --model), or the
    /// line's size and zone → lane table for a model file that has none.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Observer file to write (TOML).
    #[arg(long)]
    out: PathBuf,
    /// β of the dynamic compensator G_c (Eq. 5.33), 0 ≤ β < 1 (default: control.imc.filter_beta
    /// of --config, else the shipped 0.9).
    #[arg(long)]
    beta: Option<f64>,
    /// Eigenvalue region of A − KC (Eq. 5.24), −1 < lo < hi < 1.
    /// (The default keeps the observer slow enough not to amplify the gauge's noise;
    /// docs/observer.md.)
    #[arg(long, default_value_t = line_design_settings().region.lo, allow_negative_numbers = true)]
    region_lo: f64,
    #[arg(long, default_value_t = line_design_settings().region.hi, allow_negative_numbers = true)]
    region_hi: f64,
    /// Seed of the genetic search (mode k uses seed + k).
    #[arg(long, default_value_t = line_design_settings().ga.seed)]
    seed: u64,
}

/// β without --beta or a config: the shipped `control.imc.filter_beta`.
const SHIPPED_BETA: f64 = 0.9;

pub fn run(a: DesignArgs) -> ExitCode {
    let DesignCmd::Observer(o) = a.cmd;
    match observer(&o) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(e)) => {
            eprintln!("{e}");
            ExitCode::from(2)
        }
        Err(Failure::Run(e)) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

enum Failure {
    Input(String),
    Run(String),
}

fn observer(a: &ObserverArgs) -> Result<(), Failure> {
    let cfg = a
        .config
        .as_deref()
        .map(RuntimeConfig::load)
        .transpose()
        .map_err(|e| Failure::Input(e.to_string()))?;
    let (model, source) = match (&a.model, &cfg) {
        (Some(path), cfg) => (
            model_of_file(path, cfg.as_ref())?,
            path.display().to_string(),
        ),
        (None, Some(cfg)) => (cfg.control.model.clone(), cfg.file.display().to_string()),
        (None, None) => return Err(Failure::Input("give --model or --config".into())),
    };
    let beta = a
        .beta
        .or(cfg.as_ref().map(|c| c.control.imc.filter_beta))
        .unwrap_or(SHIPPED_BETA);
    if !(beta.is_finite() && (0.0..1.0).contains(&beta)) {
        return Err(Failure::Input(format!(
            "--beta: must be in [0, 1), got {beta}"
        )));
    }
    let Some(region) = EigenRegion::new(a.region_lo, a.region_hi) else {
        return Err(Failure::Input(format!(
            "--region-lo, --region-hi: need −1 < lo < hi < 1, got {} and {}",
            a.region_lo, a.region_hi
        )));
    };
    if a.seed > i64::MAX as u64 {
        return Err(Failure::Input(
            "--seed: at most 2^63 − 1 (a TOML integer)".into(),
        ));
    }
    let mut settings = DesignSettings {
        region,
        ..line_design_settings()
    };
    settings.ga.seed = a.seed;
    let started = std::time::Instant::now();
    let file = filmcd::runtime::observer::design(&model, &source, &settings, beta)
        .map_err(Failure::Run)?;
    let d = &file.design;
    println!(
        "designed {} spatial modes ({} zones × {} lanes) in {:.1} s, eigenvalues in [{}, {}]: \
         J₁ {:.4} (Kalman gain {:.4}, J₁ × {:.3}), J₂ {:.4} (Kalman {:.4}); β {beta}",
        file.modes.len(),
        model.zones,
        model.lanes,
        started.elapsed().as_secs_f64(),
        d.region_lo,
        d.region_hi,
        d.j1,
        d.kalman_j1,
        d.j1 / d.kalman_j1,
        d.j2,
        d.kalman_j2,
    );
    let text = toml::to_string(&file).map_err(|e| Failure::Run(format!("serialising: {e}")))?;
    let header = format!(
        "# Observer gains (filmcd design observer --model/--config {source}); load with\n\
         # [control.observer] design_file. Format version {}.\n",
        file.version
    );
    write_file(&a.out, &(header + &text))
}

/// The controllers' model of a model file, sized from its [ident] or the config's [line].
fn model_of_file(path: &Path, cfg: Option<&RuntimeConfig>) -> Result<ControlModel, Failure> {
    let input = |s: String| Failure::Input(s);
    let text = std::fs::read_to_string(path)
        .map_err(|e| input(format!("{}: cannot read: {e}", path.display())))?;
    let f: ControlModelFile = parse_toml(path, &text).map_err(|e| input(e.to_string()))?;
    let (zones, lanes) = match (&f.ident, cfg) {
        (Some(id), _) => (id.zones, id.lanes),
        (None, Some(c)) => (c.zones, c.lanes),
        (None, None) => {
            return Err(input(format!(
                "{}: ident: missing, so the line's size is unknown: give --config",
                path.display()
            )));
        }
    };
    if let Some(c) = cfg
        && (c.zones, c.lanes) != (zones, lanes)
    {
        return Err(input(format!(
            "{}: ident.zones: the model is for {zones} zones × {lanes} lanes, {} has {} × {}",
            path.display(),
            c.file.display(),
            c.zones,
            c.lanes
        )));
    }
    let m = f.control.model;
    if m.delay < 1 {
        return Err(input(format!(
            "{}: control.model.delay: must be at least 1, got {}",
            path.display(),
            m.delay
        )));
    }
    let model = ControlModel {
        zones,
        lanes,
        kp: m.kp,
        sigma2: m.sigma2,
        lanes_per_zone: m.lanes_per_zone,
        centre_offset: m.centre_offset,
        alpha: m.alpha,
        delay: m.delay as usize,
        zone_centres: f
            .lanemap
            .map(|l| l.zone_centre_lanes)
            .or_else(|| cfg.and_then(|c| c.control.model.zone_centres.clone())),
    };
    model
        .validate()
        .map_err(|e| input(format!("{}: control.{e}", path.display())))?;
    Ok(model)
}

/// Writes `text` to `path` through a temporary file, so a failed run leaves no half file.
fn write_file(path: &Path, text: &str) -> Result<(), Failure> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(|e| Failure::Run(format!("writing {}: {e}", path.display())))?;
    println!("wrote {}", path.display());
    Ok(())
}
