//! `filmcd ident prbs`: the open-loop PRBS experiment of thesis Appendix B.1 steps 1–3.
//!
//! Every excited zone follows the same maximal-length sequence, circularly shifted by
//! ⌊P / zones⌋ bits so the zones are uncorrelated (`Prbs::channel_shift`), between operating
//! point ± amplitude. Edge zones (`--edge-zones`, default `control.edge_zones`) stay at the
//! operating point and are not recorded, as the thesis removes the edges (8 × 8 from 10 zones).
//! One CSV row per traverse: y of that traverse, u applied on its arrival (see
//! `filmcd_core::ident::record`).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, ValueEnum};
use filmcd_core::ident::record;
use filmcd_core::ident::{Prbs, PrbsSpec};

use super::link::LineLink;
use super::{Failure, load_config, now_unix, write_file};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Outputs {
    /// Every lane of the lane profile.
    Lanes,
    /// The zone profile (lanes mapped to zones by the lane map): the thesis' "lanes for
    /// controlling purposes", one per actuator.
    Zones,
}

#[derive(Args, Debug)]
pub struct PrbsArgs {
    /// Runtime config of the running line (its control task placed "external").
    #[arg(long, default_value = "runtime-config/line.toml")]
    config: PathBuf,
    /// CSV file to write.
    #[arg(long)]
    out: PathBuf,
    /// LFSR order n: the sequence repeats after 2^n − 1 bits.
    #[arg(long, default_value_t = 7)]
    order: u32,
    /// Traverses each bit is held for.
    #[arg(long, default_value_t = 2)]
    clock_period: usize,
    /// Excitation amplitude around the operating point, %.
    #[arg(long, default_value_t = 5.0)]
    amplitude: f64,
    /// Traverses to record (default: one period of the sequence).
    #[arg(long)]
    traverses: Option<usize>,
    /// Zones at each edge held at the operating point and left out of the record.
    #[arg(long)]
    edge_zones: Option<usize>,
    /// What the y columns are.
    #[arg(long, value_enum, default_value_t = Outputs::Lanes)]
    outputs: Outputs,
    /// Traverses at the operating point before recording starts.
    #[arg(long, default_value_t = 2)]
    settle: usize,
    /// Wall seconds to wait for one traverse before giving up.
    #[arg(long, default_value_t = 120.0)]
    traverse_timeout: f64,
}

pub fn run(a: PrbsArgs) -> Result<(), Failure> {
    let cfg = load_config(&a.config)?;
    let input = |s: String| Failure::Input(s);
    if !(a.amplitude.is_finite() && a.amplitude > 0.0 && a.amplitude <= 50.0) {
        return Err(input(format!(
            "--amplitude: must be a % in (0, 50], got {}",
            a.amplitude
        )));
    }
    let prbs = Prbs::new(PrbsSpec {
        order: a.order,
        clock_period: a.clock_period,
        low: -a.amplitude,
        high: a.amplitude,
    })
    .map_err(|e| input(e.to_string()))?;
    let edge = a.edge_zones.unwrap_or(cfg.control.edge_zones);
    if 2 * edge >= cfg.zones {
        return Err(input(format!(
            "--edge-zones: {edge} at each edge leaves no zone of {} to excite",
            cfg.zones
        )));
    }
    let excited: Vec<usize> = (edge..cfg.zones - edge).collect();
    let shifts: Vec<usize> = (0..excited.len())
        .map(|c| prbs.channel_shift(c, excited.len()))
        .collect::<Result<_, _>>()
        .map_err(|e| input(format!("{e}: raise --order")))?;
    let traverses = a.traverses.unwrap_or(prbs.period_samples());
    if traverses < 10 {
        return Err(input(format!(
            "--traverses: at least 10 are needed, got {traverses}"
        )));
    }
    if !(a.traverse_timeout.is_finite() && a.traverse_timeout > 0.0) {
        return Err(input(format!(
            "--traverse-timeout: must be a positive number of seconds, got {}",
            a.traverse_timeout
        )));
    }
    let output_ids: Vec<usize> = match a.outputs {
        Outputs::Lanes => (0..cfg.lanes).collect(),
        Outputs::Zones => excited.clone(),
    };
    super::warn_filters(&cfg);

    let mut link = LineLink::connect(&cfg, Duration::from_secs_f64(a.traverse_timeout))?;
    let op: Vec<f64> = link.sent_pct().to_vec();
    for &z in &excited {
        if op[z] - a.amplitude < 0.0 || op[z] + a.amplitude > 100.0 {
            return Err(input(format!(
                "zone {z}: operating point {} % ± {} % leaves 0..=100 %",
                op[z], a.amplitude
            )));
        }
    }

    let mut text = String::new();
    let _ = writeln!(
        text,
        "# filmcd ident prbs on line {} (config {}), unix time {}",
        cfg.line_id,
        a.config.display(),
        now_unix()
    );
    let _ = writeln!(
        text,
        "# Open-loop PRBS experiment, thesis Appendix B.1. One row per traverse: y = that \
         traverse's profile, u = setpoints applied when it arrived (so y(k) answers u(k-1), …)."
    );
    let _ = writeln!(
        text,
        "# units: traverse = gauge traverse id; u<zone> = heater setpoint, % (0-100); y<i> = \
         thickness, % deviation from the scan mean (Eq. 4.3), outputs = {:?} (lanes: lane index; \
         zones: lanes mapped to zone i by the lane map)",
        a.outputs
    );
    let _ = writeln!(
        text,
        "# prbs: order {} (period {} bits), clock_period {} traverses, amplitude ±{} %, \
         shifts {:?} bits; edge_zones {edge} held at the operating point",
        a.order,
        prbs.period_bits(),
        a.clock_period,
        a.amplitude,
        shifts
    );
    let _ = writeln!(
        text,
        "# operating point, %: {:?}; lanemap.filter_alpha {}, tilt_alpha {}; scheduler.period_ms {}",
        op,
        cfg.lanemap.filter_alpha,
        cfg.lanemap.tilt_alpha,
        cfg.scheduler.period.as_secs_f64() * 1e3
    );
    let _ = writeln!(text, "{}", record::header(&excited, &output_ids));

    if let Err(e) = run_experiment(&mut link, &a, &op, &excited, &prbs, &shifts, &mut text) {
        link.restore(&op, super::RESTORE_WAIT);
        return Err(e);
    }
    link.set_targets(&op)?;
    link.wait_traverse(false)?;
    write_file(&a.out, &text)?;
    println!(
        "recorded {traverses} traverses of {} inputs / {} outputs to {}",
        excited.len(),
        output_ids.len(),
        a.out.display()
    );
    Ok(())
}

/// Runs the experiment, appending one CSV row per traverse to `text`.
fn run_experiment(
    link: &mut LineLink,
    a: &PrbsArgs,
    op: &[f64],
    excited: &[usize],
    prbs: &Prbs,
    shifts: &[usize],
    text: &mut String,
) -> Result<(), Failure> {
    let traverses = a.traverses.unwrap_or(prbs.period_samples());
    let outputs = match a.outputs {
        Outputs::Lanes => link.lanes(),
        Outputs::Zones => excited.len(),
    };
    let mut targets = op.to_vec();
    link.set_targets(&targets)?;
    for k in 0..a.settle {
        link.wait_traverse(k > 0)?;
    }
    let mut u = vec![0.0; excited.len()];
    let mut y = vec![0.0; outputs];
    for k in 0..traverses {
        let info = link.wait_traverse(true)?;
        if !info.valid || info.invalid_lanes > 0 {
            return Err(Failure::Run(anyhow::anyhow!(
                "traverse {} is not usable ({} lanes without data): the record must be complete",
                info.id,
                info.invalid_lanes
            )));
        }
        for (c, &z) in excited.iter().enumerate() {
            targets[z] = op[z] + prbs.value(shifts[c], k);
            u[c] = targets[z];
        }
        link.set_targets(&targets)?;
        match a.outputs {
            Outputs::Lanes => y.copy_from_slice(link.lane_pct()),
            Outputs::Zones => {
                for (o, &z) in y.iter_mut().zip(excited) {
                    *o = link.zone_pct()[z];
                }
            }
        }
        let _ = writeln!(text, "{}", record::row(info.id, &u, &y));
    }
    Ok(())
}
