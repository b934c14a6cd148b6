//! `filmcd ident n4sid`: subspace identification of a recorded experiment (thesis Appendix B.1
//! step 4, B.3): the first part of the record estimates the model, the rest validates it with
//! ψ_i of Eq. B.6 per output. `--cd` uses the spatially reduced identification for full-width
//! records (`filmcd_core::ident::identify_cd`, docs/identification.md).

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::{Args, ValueEnum};
use filmcd_core::ident::record::{self, Record};
use filmcd_core::ident::{
    ModeSelection, N4sidSettings, OrderSelection, SpatialBasis, Weighting, identify, identify_cd,
};
use filmcd_core::model::IdentifiedModel;

use super::{Failure, write_file};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum WeightingArg {
    Moesp,
    N4sid,
}

#[derive(Args, Debug)]
pub struct N4sidArgs {
    /// Recorded experiment (CSV from `filmcd ident prbs`).
    #[arg(long)]
    data: PathBuf,
    /// Model file to write (TOML).
    #[arg(long)]
    out: PathBuf,
    /// Model order n (default: chosen from the singular values).
    #[arg(long)]
    order: Option<usize>,
    /// Weighting of the projection before the SVD.
    #[arg(long, value_enum, default_value_t = WeightingArg::Moesp)]
    weighting: WeightingArg,
    /// Block rows i of the Hankel matrices.
    #[arg(long, default_value_t = 10)]
    block_rows: usize,
    /// Fraction of the record (its end) kept for validation.
    #[arg(long, default_value_t = 0.25)]
    validation_fraction: f64,
    /// Spatially reduced identification: one small model per spatial mode of the gain.
    #[arg(long)]
    cd: bool,
    /// With --cd: FIR lags of the gain estimate that gives the spatial modes.
    #[arg(long, default_value_t = 10)]
    fir_lags: usize,
    /// With --cd: keep modes whose gain is at least this fraction of the largest.
    #[arg(long, default_value_t = 0.05)]
    mode_ratio: f64,
}

fn settings(a: &N4sidArgs) -> N4sidSettings {
    N4sidSettings {
        weighting: match a.weighting {
            WeightingArg::Moesp => Weighting::Moesp,
            WeightingArg::N4sid => Weighting::N4sid,
        },
        block_rows: a.block_rows,
        order: match a.order {
            Some(n) => OrderSelection::Fixed(n),
            None => N4sidSettings::default().order,
        },
        ..N4sidSettings::default()
    }
}

pub fn run(a: N4sidArgs) -> Result<(), Failure> {
    let input = |s: String| Failure::Input(s);
    if !(a.validation_fraction.is_finite()
        && a.validation_fraction > 0.0
        && a.validation_fraction < 1.0)
    {
        return Err(input(format!(
            "--validation-fraction: must be in (0, 1), got {}",
            a.validation_fraction
        )));
    }
    if !(a.mode_ratio.is_finite() && a.mode_ratio > 0.0 && a.mode_ratio <= 1.0) {
        return Err(input(format!(
            "--mode-ratio: must be in (0, 1], got {}",
            a.mode_ratio
        )));
    }
    let text = std::fs::read_to_string(&a.data)
        .map_err(|e| input(format!("{}: cannot read: {e}", a.data.display())))?;
    let rec = record::parse(&text).map_err(|e| input(format!("{}: {e}", a.data.display())))?;
    let n = rec.data.samples();
    let at = ((1.0 - a.validation_fraction) * n as f64).round() as usize;
    let (est, val) = rec
        .data
        .split_at(at)
        .map_err(|e| input(format!("{}: {e}", a.data.display())))?;
    let s = settings(&a);
    let model: IdentifiedModel = if a.cd {
        let basis =
            SpatialBasis::estimate(&est, a.fir_lags, ModeSelection::RelativeGain(a.mode_ratio))
                .map_err(|e| input(format!("{}: {e}", a.data.display())))?;
        identify_cd(&est, &val, &basis, &s)
            .and_then(|m| m.to_identified().map_err(Into::into))
            .map_err(|e| input(format!("{}: {e}", a.data.display())))?
    } else {
        identify(&est, &val, &s).map_err(|e| input(format!("{}: {e}", a.data.display())))?
    };
    report(&rec, &model);
    write_model(&a, &rec, &model)
}

fn report(rec: &Record, m: &IdentifiedModel) {
    println!(
        "{}: order {} ({}), spectral radius {:.4}, {} estimation / {} validation samples",
        m.meta.method,
        m.meta.order,
        m.meta.order_rule,
        m.meta.spectral_radius,
        m.meta.estimation_samples,
        m.meta.validation_samples
    );
    for (id, psi) in rec.output_ids.iter().zip(&m.meta.fit_percent) {
        println!("  y{id}: fit {psi:.2} %");
    }
    println!("min fit {:.2} %", m.meta.min_fit());
}

fn write_model(a: &N4sidArgs, rec: &Record, m: &IdentifiedModel) -> Result<(), Failure> {
    let body = toml::to_string(&m.to_file()).map_err(|e| Failure::Run(e.into()))?;
    let mut text = String::new();
    let _ = writeln!(
        text,
        "# filmcd ident n4sid --data {} ({} weighting, {} block rows{})",
        a.data.display(),
        m.meta.method,
        m.meta.block_rows,
        if a.cd { ", spatially reduced" } else { "" }
    );
    let _ = writeln!(
        text,
        "# x(k+1) = A x(k) + B (u(k) - input_offset), y(k) = C x(k) + D (u(k) - input_offset) + output_offset"
    );
    let _ = writeln!(
        text,
        "# inputs (columns of B, D) are zones {:?}; outputs (rows of C, D) are {:?}",
        rec.input_ids, rec.output_ids
    );
    for c in &rec.comments {
        let _ = writeln!(text, "# data: {c}");
    }
    text.push('\n');
    text.push_str(&body);
    write_file(&a.out, &text)?;
    // Read back through the one loader the runtime uses: what was written must load, stable
    // and with its modal form intact, or the experiment is reported failed now, not at use.
    filmcd::config::load_state_space(&a.out).map_err(|e| Failure::Run(e.into()))?;
    println!("wrote {}", a.out.display());
    Ok(())
}
