//! `filmcd ident bump`: the automated bump test (thesis §4.2.1, Fig. 4.7's experiment).
//!
//! Zones are bumped in interleaved groups (zones `spacing` apart, so their responses barely
//! overlap; the fit separates what overlap remains). Per group: `settle` traverses at the
//! operating point (the last `baseline` are the baseline; the last of all triggers the step),
//! then `hold` traverses with the group stepped by `step` %, then back to the operating point.
//! Each group is fitted by `filmcd_core::ident::bump::fit_bump`, the groups are combined by
//! `control_model_file`, and the model file is written in the runtime's config format.

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;
use filmcd::config::RuntimeConfig;
use filmcd_core::ident::bump::{
    BumpDesign, BumpExperiment, BumpSettings, GroupResult, ZoneBump, control_model_file, fit_bump,
};
use filmcd_core::lanemap::zone_centres;
use filmcd_core::response::shape::ShapeKind;
use nalgebra::DMatrix;

use super::RESTORE_WAIT;
use super::link::LineLink;
use super::{Failure, load_config, now_unix, parse_zones, write_file};

#[derive(Args, Debug)]
pub struct BumpArgs {
    /// Runtime config of the running line (its control task placed "external").
    #[arg(long, default_value = "runtime-config/line.toml")]
    config: PathBuf,
    /// Model file to write (TOML; name it in `[control] model_file`).
    #[arg(long, default_value = "ident-model.toml")]
    out: PathBuf,
    /// Zones to bump: "all" or a list of zones and ranges, e.g. "0-19" or "2,5,8".
    #[arg(long, default_value = "all")]
    zones: String,
    /// Setpoint step, % (may be negative).
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    step: f64,
    /// Zones between two zones of one group.
    #[arg(long, default_value_t = 4)]
    spacing: usize,
    /// Baseline traverses averaged before each step.
    #[arg(long, default_value_t = 3)]
    baseline: usize,
    /// Traverses recorded after each step (default: delay + time to 98 % of the configured model).
    #[arg(long)]
    hold: Option<usize>,
    /// Traverses at the operating point before each group (default: the hold).
    #[arg(long)]
    settle: Option<usize>,
    /// Also fit the four-parameter industrial shape (recorded in the file's [ident] section).
    #[arg(long)]
    industrial: bool,
    /// Half-width of the window searched for each zone's centre, lanes.
    #[arg(long, default_value_t = 5.0)]
    search_half_width: f64,
    /// Largest delay tried, traverses.
    #[arg(long, default_value_t = 10)]
    max_delay: usize,
    /// Wall seconds to wait for one traverse before giving up.
    #[arg(long, default_value_t = 120.0)]
    traverse_timeout: f64,
}

/// Traverses for the configured model's step response to reach 98 %, after its delay.
fn default_hold(cfg: &RuntimeConfig) -> usize {
    let m = &cfg.control.model;
    let settle = if m.alpha > 0.0 {
        (0.02f64.ln() / m.alpha.ln()).ceil() as usize
    } else {
        1
    };
    m.delay + settle + 2
}

fn check_args(a: &BumpArgs, hold: usize, settle: usize) -> Result<(), Failure> {
    let bad = |s: String| Err(Failure::Input(s));
    if !(a.step.is_finite() && a.step != 0.0 && a.step.abs() <= 50.0) {
        return bad(format!(
            "--step: must be a non-zero % within ±50, got {}",
            a.step
        ));
    }
    if a.spacing == 0 {
        return bad("--spacing: must be at least 1 zone".into());
    }
    if a.baseline == 0 {
        return bad("--baseline: must be at least 1 traverse".into());
    }
    if hold < 6 {
        return bad(format!("--hold: must be at least 6 traverses, got {hold}"));
    }
    if settle < a.baseline + 1 {
        return bad(format!(
            "--settle: must exceed --baseline ({}), got {settle}",
            a.baseline
        ));
    }
    if !(a.search_half_width.is_finite() && a.search_half_width >= 1.0) {
        return bad(format!(
            "--search-half-width: must be at least 1 lane, got {}",
            a.search_half_width
        ));
    }
    if !(a.traverse_timeout.is_finite() && a.traverse_timeout > 0.0) {
        return bad(format!(
            "--traverse-timeout: must be a positive number of seconds, got {}",
            a.traverse_timeout
        ));
    }
    Ok(())
}

pub fn run(a: BumpArgs) -> Result<(), Failure> {
    let cfg = load_config(&a.config)?;
    let hold = a.hold.unwrap_or_else(|| default_hold(&cfg));
    let settle = a.settle.unwrap_or(hold);
    check_args(&a, hold, settle)?;
    let zones = parse_zones(&a.zones, cfg.zones)?;
    super::warn_filters(&cfg);
    let nominal = zone_centres(&cfg.lanemap.zone_map, cfg.lanes, cfg.zones);
    let groups: Vec<Vec<usize>> = (0..a.spacing)
        .map(|g| {
            zones
                .iter()
                .copied()
                .filter(|z| z % a.spacing == g)
                .collect()
        })
        .filter(|g: &Vec<usize>| !g.is_empty())
        .collect();

    let mut link = LineLink::connect(&cfg, Duration::from_secs_f64(a.traverse_timeout))?;
    let op: Vec<f64> = link.sent_pct().to_vec();
    for &z in &zones {
        let v = op[z] + a.step;
        if !(0.0..=100.0).contains(&v) {
            return Err(Failure::Input(format!(
                "zone {z}: operating point {} % + step {} % leaves 0..=100 %",
                op[z], a.step
            )));
        }
    }
    if a.step.abs() > cfg.writer.bolt.max_move_pct_per_write {
        tracing::warn!(
            "--step {} % exceeds writer.max_move_pct: the step is spread over several writes",
            a.step
        );
    }
    let settings = BumpSettings {
        shape: ShapeKind::Gaussian,
        max_delay: a.max_delay,
        search_half_width: a.search_half_width,
    };
    // Record every group first: the fits take seconds, and the setpoint service must not go
    // quiet meanwhile (the writer would hold and this process would miss traverses).
    let mut experiments = Vec::with_capacity(groups.len());
    for group in &groups {
        let bumps: Vec<ZoneBump> = group
            .iter()
            .map(|&zone| ZoneBump {
                zone,
                step: a.step,
                nominal_centre: nominal[zone],
            })
            .collect();
        let profiles = match record_group(&mut link, &op, &bumps, a.baseline, hold, settle) {
            Ok(p) => p,
            Err(e) => {
                link.restore(&op, RESTORE_WAIT);
                return Err(e);
            }
        };
        experiments.push(BumpExperiment {
            profiles,
            bump_start: a.baseline,
            bumps,
        });
    }
    // Leave the line at its operating point.
    link.set_targets(&op)?;
    link.wait_traverse(false)?;
    drop(link);

    let mut results = Vec::with_capacity(experiments.len());
    for (gi, exp) in experiments.into_iter().enumerate() {
        let fit = fit_bump(&exp, &settings).map_err(|e| {
            Failure::Run(anyhow::anyhow!("group {gi} (zones {:?}): {e}", groups[gi]))
        })?;
        let industrial = if a.industrial {
            let s = BumpSettings {
                shape: ShapeKind::Industrial,
                ..settings
            };
            fit_bump(&exp, &s).ok().map(|f| f.shape)
        } else {
            None
        };
        eprintln!(
            "group {gi}: zones {:?}: {:?}, delay {} α {:.3}, residual {:.4} %",
            groups[gi], fit.shape, fit.dynamics.delay, fit.dynamics.alpha, fit.residual_rms
        );
        results.push(GroupResult {
            bumps: exp.bumps,
            fit,
            industrial,
        });
    }

    let design = BumpDesign {
        zones: cfg.zones,
        lanes: cfg.lanes,
        baseline_traverses: a.baseline,
        response_traverses: hold + 1,
    };
    let file = control_model_file(&results, design).map_err(|e| Failure::Run(e.into()))?;
    let m = file.control.model;
    println!(
        "kp {:.4}  sigma2 {:.3} lanes²  alpha {:.3}  delay {}  lanes_per_zone {:.3}  centre_offset {:.3}",
        m.kp, m.sigma2, m.alpha, m.delay, m.lanes_per_zone, m.centre_offset
    );
    let body = toml::to_string(&file).map_err(|e| Failure::Run(e.into()))?;
    let text = format!(
        "# filmcd ident bump on line {} (config {}), unix time {}\n\
         # step {} % on zones {:?} in groups {} apart; {} baseline + {} response traverses each.\n\
         # Load it with `[control] model_file = \"{}\"` in line.toml (docs/identification.md).\n\n{body}",
        cfg.line_id,
        a.config.display(),
        now_unix(),
        a.step,
        zones,
        a.spacing,
        a.baseline,
        hold + 1,
        a.out.display(),
    );
    write_file(&a.out, &text)?;
    println!("wrote {}", a.out.display());
    Ok(())
}

/// Runs one group: returns lanes × (baseline + 1 + hold) profiles, the step applied on the
/// arrival of column `baseline` (so column `baseline` shows no response and the fitted delay is
/// the controllers' d of Eq. 5.1).
fn record_group(
    link: &mut LineLink,
    op: &[f64],
    bumps: &[ZoneBump],
    baseline: usize,
    hold: usize,
    settle: usize,
) -> Result<DMatrix<f64>, Failure> {
    let lanes = link.lanes();
    let cols = baseline + 1 + hold;
    let mut profiles = DMatrix::zeros(lanes, cols);
    link.set_targets(op)?;
    let mut stepped = op.to_vec();
    for b in bumps {
        stepped[b.zone] += b.step;
    }
    let first_recorded = settle - baseline - 1;
    for k in 0..settle + hold {
        let info = link.wait_traverse(k > 0)?;
        if k < first_recorded {
            continue;
        }
        if !info.valid || info.invalid_lanes > 0 {
            return Err(Failure::Run(anyhow::anyhow!(
                "traverse {} is not usable ({} lanes without data, valid = {}): a bump test \
                 needs every traverse of the record",
                info.id,
                info.invalid_lanes,
                info.valid
            )));
        }
        let col = k - first_recorded;
        profiles.column_mut(col).copy_from_slice(link.lane_pct());
        if col == baseline {
            link.set_targets(&stepped)?;
        }
    }
    Ok(profiles)
}
