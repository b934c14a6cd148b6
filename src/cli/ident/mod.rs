//! `filmcd ident bump|prbs|n4sid`: identification experiments on the running line and the
//! subspace identification of a recorded experiment (thesis §4.2.1 and Appendix B;
//! docs/identification.md).
//!
//! The experiments run as the control task in a process of their own ([`link`]): the runtime
//! places the control task `external`, and this command publishes on its service.

mod bump;
mod link;
mod n4sid;
mod prbs;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Subcommand};
use filmcd::config::RuntimeConfig;

#[derive(Args, Debug)]
pub struct IdentArgs {
    #[command(subcommand)]
    cmd: IdentCmd,
}

#[derive(Subcommand, Debug)]
enum IdentCmd {
    /// Bump test: step groups of zones, fit gain, width, dynamics and alignment, write a model
    /// file the runtime loads (`[control] model_file`).
    Bump(bump::BumpArgs),
    /// Open-loop PRBS experiment around the operating point, recorded as CSV.
    Prbs(prbs::PrbsArgs),
    /// Subspace identification (N4SID/MOESP) of a recorded CSV experiment.
    N4sid(n4sid::N4sidArgs),
}

/// How long a failed experiment keeps commanding the operating point before it exits.
const RESTORE_WAIT: Duration = Duration::from_secs(2);

/// How a command failed: bad input (exit 2) or a failure while running (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    #[error("{0}")]
    Input(String),
    #[error("{0:#}")]
    Run(anyhow::Error),
}

pub fn run(a: IdentArgs) -> ExitCode {
    let result = match a.cmd {
        IdentCmd::Bump(b) => bump::run(b),
        IdentCmd::Prbs(p) => prbs::run(p),
        IdentCmd::N4sid(n) => n4sid::run(n),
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

/// Writes `text` to `path` through a temporary file, so a failed run leaves no half file.
fn write_file(path: &PathBuf, text: &str) -> Result<(), Failure> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(|e| Failure::Run(anyhow::anyhow!("writing {}: {e}", path.display())))
}

/// `--zones`: "all", or a comma list of zones and inclusive ranges ("0-9,12").
fn parse_zones(spec: &str, zones: usize) -> Result<Vec<usize>, Failure> {
    let bad = |why: String| Failure::Input(format!("--zones {spec:?}: {why}"));
    if spec.trim() == "all" {
        return Ok((0..zones).collect());
    }
    let mut out = Vec::new();
    for part in spec.split(',') {
        let part = part.trim();
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let num = |s: &str| {
            s.parse::<usize>()
                .map_err(|_| bad(format!("{s:?} is not a zone number")))
        };
        let (a, b) = (num(a)?, num(b)?);
        if a > b || b >= zones {
            return Err(bad(format!(
                "{part:?} must be zones in 0..={} in increasing order",
                zones - 1
            )));
        }
        out.extend(a..=b);
    }
    out.sort_unstable();
    out.dedup();
    if out.is_empty() {
        return Err(bad("names no zone".into()));
    }
    Ok(out)
}

/// The lane map's filters add dynamics of their own to the profile an experiment records: the
/// exponential profile filter a pole, the tilt filter a direction-alternating tilt error while
/// the CD tilt moves. Identify with both at 0 (docs/identification.md), or know what you get.
fn warn_filters(cfg: &RuntimeConfig) {
    if cfg.lanemap.filter_alpha > 0.0 {
        tracing::warn!(
            filter_alpha = cfg.lanemap.filter_alpha,
            "lanemap.filter_alpha > 0: the identified dynamics include the profile filter's pole"
        );
    }
    if cfg.lanemap.tilt_alpha > 0.0 {
        tracing::warn!(
            tilt_alpha = cfg.lanemap.tilt_alpha,
            "lanemap.tilt_alpha > 0: CD tilt changes during the experiment are partly read as MD slope"
        );
    }
}

/// Seconds since the Unix epoch, for provenance lines.
fn now_unix() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zone_lists_and_ranges_parse_and_bad_ones_are_refused() {
        assert_eq!(parse_zones("all", 3).unwrap(), vec![0, 1, 2]);
        assert_eq!(parse_zones("0-2, 5,4", 8).unwrap(), vec![0, 1, 2, 4, 5]);
        assert!(matches!(parse_zones("3-1", 8), Err(Failure::Input(_))));
        assert!(matches!(parse_zones("8", 8), Err(Failure::Input(_))));
        assert!(matches!(parse_zones("x", 8), Err(Failure::Input(_))));
    }
}
