//! `filmcd fdd evaluate`: a recording (`filmcd run --record`) replayed through a design by the
//! runtime's own traverse rule: the faults diagnosed (§6.4: the exceeding generator with the
//! largest |r − centre| / limit) as runs of traverses, and every residual as CSV.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;
use filmcd::tasks::fdd::TraverseMonitor;

use super::{Failure, load_config, recorded_traverses, target_name, write_file};

#[derive(Args, Debug)]
pub struct EvaluateArgs {
    /// The recording (`filmcd run --record`).
    #[arg(long)]
    record: PathBuf,
    /// The design file (`filmcd fdd design --out`).
    #[arg(long)]
    design: PathBuf,
    /// The runtime config the recording was made with.
    #[arg(long, default_value = "runtime-config/line.toml")]
    config: PathBuf,
    /// CSV of the residuals: traverse, cycle, ready, diagnosis, then r(k) per generator.
    #[arg(long)]
    csv: Option<PathBuf>,
}

pub fn run(a: EvaluateArgs) -> Result<(), Failure> {
    let cfg = load_config(&a.config)?;
    let design =
        filmcd::config::load_design(&a.design).map_err(|e| Failure::Input(e.to_string()))?;
    if (design.lanes(), design.zones()) != (cfg.lanes, cfg.zones) {
        return Err(Failure::Input(format!(
            "{}: the design is for {} lanes × {} zones, the line has {} × {}",
            a.design.display(),
            design.lanes(),
            design.zones(),
            cfg.lanes,
            cfg.zones
        )));
    }
    let traverses = recorded_traverses(&cfg, &a.record)?;
    let mut m = TraverseMonitor::new(&design);
    let mut csv = String::from("traverse,cycle,ready,diagnosis");
    for g in design.generators() {
        let _ = write!(csv, ",{}", target_name(g.target).replace(' ', "_"));
    }
    csv.push('\n');
    // (target, first traverse, last traverse, largest ratio)
    let mut runs: Vec<(String, u64, u64, f64)> = Vec::new();
    let mut open: Option<usize> = None;
    let mut evaluated = 0;
    for t in &traverses {
        let Some(r) = m.take(t.profiles, &t.lane_pct, &t.applied_pct) else {
            open = None;
            continue;
        };
        evaluated += r.ready as u64;
        let diag = r.isolated.map(target_name);
        let _ = write!(
            csv,
            "{},{},{},{}",
            t.traverse,
            t.cycle,
            r.ready as u8,
            diag.as_deref().unwrap_or("")
        );
        for g in &r.generators {
            let _ = write!(csv, ",{:e}", g.value);
        }
        csv.push('\n');
        let ratio = r.generators.iter().map(|g| g.ratio).fold(0.0, f64::max);
        match (diag, open) {
            (Some(d), Some(i)) if runs[i].0 == d => {
                runs[i].2 = t.traverse;
                runs[i].3 = runs[i].3.max(ratio);
            }
            (Some(d), _) => {
                runs.push((d, t.traverse, t.traverse, ratio));
                open = Some(runs.len() - 1);
            }
            (None, _) => open = None,
        }
    }
    println!(
        "{} traverses replayed, {evaluated} evaluated, {} fault diagnosis run(s)",
        traverses.len(),
        runs.len()
    );
    for (target, from, to, ratio) in &runs {
        let alarm = if target == "gauge" {
            "gauge-fault".to_string()
        } else {
            format!("actuator-fault zone {}", target.trim_start_matches("bolt "))
        };
        println!("{alarm}: traverses {from}..={to}, largest |r - centre| / limit {ratio:.2}");
    }
    if let Some(p) = &a.csv {
        write_file(p, &csv)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
