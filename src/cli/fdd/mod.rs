//! `filmcd fdd design|evaluate`: the fault monitor's design from a state-space model, with
//! thresholds from a fault-free recording, and the offline evaluation of a recording against a
//! design (docs/fdd.md).

mod design;
mod evaluate;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Subcommand};
use filmcd::config::RuntimeConfig;
use filmcd::runtime::ReplayedTraverse;

#[derive(Args, Debug)]
pub struct FddArgs {
    #[command(subcommand)]
    cmd: FddCmd,
}

#[derive(Subcommand, Debug)]
enum FddCmd {
    /// Design the residual generators (gauge and every bolt) and, from a fault-free recording,
    /// their thresholds; write the design file `[fdd] design_file` names.
    Design(design::DesignArgs),
    /// Replay a recording (`filmcd run --record`) through a design: print the faults it
    /// diagnoses and write every residual as CSV.
    Evaluate(evaluate::EvaluateArgs),
}

/// How a command failed: bad input (exit 2) or a failure while running (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    #[error("{0}")]
    Input(String),
    #[error("{0:#}")]
    Run(anyhow::Error),
}

pub fn run(a: FddArgs) -> ExitCode {
    let result = match a.cmd {
        FddCmd::Design(d) => design::run(d),
        FddCmd::Evaluate(e) => evaluate::run(e),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(e)) => {
            eprintln!("{e}");
            ExitCode::from(2)
        }
        Err(Failure::Run(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn load_config(path: &Path) -> Result<RuntimeConfig, Failure> {
    RuntimeConfig::load(path).map_err(|e| Failure::Input(e.to_string()))
}

/// One recorded traverse the monitor takes: the ones the control task would have posted.
pub(crate) struct Traverse {
    pub traverse: u64,
    pub cycle: u64,
    pub profiles: u64,
    pub lane_pct: Vec<f64>,
    pub applied_pct: Vec<f64>,
}

/// Replays `recording` with `cfg` and keeps every valid traverse taken after the writer
/// started (the ones the runtime's monitor steps on).
fn recorded_traverses(cfg: &RuntimeConfig, recording: &Path) -> Result<Vec<Traverse>, Failure> {
    let mut out = Vec::new();
    filmcd::runtime::replay_traverses(cfg, recording, |t: &ReplayedTraverse| {
        if t.valid && t.writer_started {
            out.push(Traverse {
                traverse: t.traverse,
                cycle: t.cycle,
                profiles: t.profiles,
                lane_pct: t.lane_pct.to_vec(),
                applied_pct: t.applied_pct.to_vec(),
            });
        }
    })
    .map_err(|e| match e {
        filmcd::runtime::RuntimeError::Recording(e) => {
            Failure::Input(format!("{}: {e}", recording.display()))
        }
        other => Failure::Run(other.into()),
    })?;
    Ok(out)
}

/// Writes `text` to `path` through a temporary file, so a failed run leaves no half file.
fn write_file(path: &PathBuf, text: &str) -> Result<(), Failure> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(|e| Failure::Run(anyhow::anyhow!("writing {}: {e}", path.display())))
}

/// "gauge" or "bolt <zone>" (1-based, as operators number zones).
fn target_name(t: filmcd_core::fdd::Target) -> String {
    match t {
        filmcd_core::fdd::Target::Gauge => "gauge".into(),
        filmcd_core::fdd::Target::Bolt(z) => format!("bolt {}", z + 1),
    }
}
