//! Identification timing and accuracy (issue "system identification maths", deliverable 5).
//!
//! Cases: (a) random 14-state 8×8 system, 2000 samples, 5 % output noise; (b) the thesis-size die
//! response (10 zones/lanes, edges removed → 8×8), 2000 samples; (c) 49 zones × 245 lanes,
//! 2000 samples, through the spatial modes. Writes the data of (a) and (b) and this
//! implementation's results as CSV under `target/ident-bench/` for `ident_compare.py`.
//!
//! Run: `cargo bench -p filmcd-core --bench ident_n4sid`

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use filmcd_core::ident::prbs::PrbsSpec;
use filmcd_core::ident::synthetic::{
    DieExperiment, Noise, random_stable_system, white_input_response,
};
use filmcd_core::ident::{
    IoData, ModeSelection, N4sidSettings, OrderSelection, SpatialBasis, Weighting, identify,
    identify_cd,
};
use filmcd_core::model::IdentifiedModel;
use filmcd_core::response::{FirstOrderDelay, SpatialResponse};
use nalgebra::Complex;

const REPEATS: usize = 3;

fn timed<T>(mut f: impl FnMut() -> T) -> (T, Duration) {
    let mut best = Duration::MAX;
    let mut out = None;
    for _ in 0..REPEATS {
        let t = Instant::now();
        let v = f();
        best = best.min(t.elapsed());
        out = Some(v);
    }
    (out.unwrap_or_else(|| unreachable!("REPEATS > 0")), best)
}

fn max_pole_error(truth: &[Complex<f64>], est: &[Complex<f64>]) -> f64 {
    truth
        .iter()
        .map(|p| {
            est.iter()
                .map(|q| (p - q).norm())
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max)
}

fn summary(id: &IdentifiedModel) -> String {
    let f = &id.meta.fit_percent;
    format!(
        "order {:>3}  ψ min {:6.2} % mean {:6.2} %  ρ(A) {:.4}",
        id.model.states(),
        id.meta.min_fit(),
        f.iter().sum::<f64>() / f.len() as f64,
        id.meta.spectral_radius
    )
}

fn write_case(
    dir: &Path,
    name: &str,
    data: &IoData,
    split: usize,
    settings: &N4sidSettings,
    id: &IdentifiedModel,
    secs: f64,
) {
    let mut csv = String::new();
    let (m, l) = (data.inputs(), data.outputs());
    let header: Vec<String> = (0..m)
        .map(|i| format!("u{i}"))
        .chain((0..l).map(|j| format!("y{j}")))
        .collect();
    let _ = writeln!(csv, "{}", header.join(","));
    for k in 0..data.samples() {
        let row: Vec<String> = data
            .u()
            .column(k)
            .iter()
            .chain(data.y().column(k).iter())
            .map(|v| format!("{v:.17e}"))
            .collect();
        let _ = writeln!(csv, "{}", row.join(","));
    }
    let mut res = String::new();
    let _ = writeln!(res, "key,index,value,imag");
    let _ = writeln!(res, "split,0,{split},0");
    let _ = writeln!(res, "block_rows,0,{},0", settings.block_rows);
    let _ = writeln!(res, "order,0,{},0", id.model.states());
    let _ = writeln!(res, "seconds,0,{secs:.6},0");
    for (i, f) in id.meta.fit_percent.iter().enumerate() {
        let _ = writeln!(res, "fit,{i},{f:.10},0");
    }
    for (i, z) in id
        .model
        .eigenvalues()
        .unwrap_or_default()
        .iter()
        .enumerate()
    {
        let _ = writeln!(res, "eig,{i},{:.15e},{:.15e}", z.re, z.im);
    }
    let ok = std::fs::write(dir.join(format!("{name}_data.csv")), csv)
        .and_then(|_| std::fs::write(dir.join(format!("{name}_rust.csv")), res));
    if let Err(e) = ok {
        eprintln!("could not write {name} CSV: {e}");
    }
}

fn main() {
    // Workspace target dir (cargo runs benches from the package directory).
    let default_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/ident-bench");
    let dir = std::env::var("IDENT_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or(default_dir);
    let _ = std::fs::create_dir_all(&dir);
    println!("best of {REPEATS} runs; CSV in {}", dir.display());

    // (a) random 14-state 8×8 system, 5 % noise per output.
    let (truth, poles) = random_stable_system(2010, 14, 8, 8);
    let (u, mut y) = white_input_response(&truth, 2000, 0.0, 1);
    let mut noise = Noise::new(2);
    for mut row in y.row_iter_mut() {
        let rms = (row.norm_squared() / row.len() as f64).sqrt();
        row.iter_mut()
            .for_each(|v| *v += 0.05 * rms * noise.normal());
    }
    let data_a = IoData::new(u, y).expect("finite synthetic data");
    let (est, val) = data_a.split_at(1500).expect("split inside the record");
    for weighting in [Weighting::Moesp, Weighting::N4sid] {
        for order in [OrderSelection::Fixed(14), N4sidSettings::default().order] {
            let s = N4sidSettings {
                weighting,
                block_rows: 10,
                order,
                ..N4sidSettings::default()
            };
            let (id, t) = timed(|| identify(&est, &val, &s).expect("identification of case a"));
            let err = max_pole_error(&poles, &id.model.eigenvalues().unwrap_or_default());
            println!(
                "(a) 8×8 n=14 N=2000 {weighting:?} {order:?}: {:8.3} s  {}  max pole error {err:.2e}",
                t.as_secs_f64(),
                summary(&id)
            );
            if weighting == Weighting::N4sid && matches!(order, OrderSelection::Fixed(_)) {
                write_case(&dir, "case_a", &data_a, 1500, &s, &id, t.as_secs_f64());
            }
        }
    }

    // (b) thesis-size die response: 10 zones, 10 lanes, c = 1, edges removed.
    let exp = DieExperiment {
        spatial: SpatialResponse {
            zones: 10,
            lanes: 10,
            lanes_per_zone: 1.0,
            sigma2: 1.0,
            centre_offset: 0.0,
        },
        dynamics: FirstOrderDelay {
            alpha: 0.6,
            delay: 1,
        },
        kp: 0.15,
        edge: 1,
        prbs: PrbsSpec {
            order: 10,
            clock_period: 1,
            low: 35.0,
            high: 45.0,
        },
        samples: 2000,
        noise_std: 0.02,
        seed: 3,
    };
    let data_b = exp.run().expect("die experiment");
    let (est, val) = data_b.split_at(1500).expect("split inside the record");
    for order in [OrderSelection::Fixed(14), N4sidSettings::default().order] {
        let s = N4sidSettings {
            weighting: Weighting::N4sid,
            order,
            ..N4sidSettings::default()
        };
        let (id, t) = timed(|| identify(&est, &val, &s).expect("identification of case b"));
        println!(
            "(b) die 8×8 N=2000 N4sid {order:?}: {:8.3} s  {}",
            t.as_secs_f64(),
            summary(&id)
        );
        // The die model's true order is 8 (first order per lane, one traverse delay): compare there.
        if matches!(order, OrderSelection::Auto { .. }) {
            write_case(&dir, "case_b", &data_b, 1500, &s, &id, t.as_secs_f64());
        }
    }

    // (c) 49 zones × 245 lanes through the spatial modes.
    let exp = DieExperiment {
        spatial: SpatialResponse::thesis_49(),
        dynamics: FirstOrderDelay {
            alpha: 0.6,
            delay: 2,
        },
        kp: 0.15,
        edge: 0,
        prbs: PrbsSpec {
            order: 11,
            clock_period: 1,
            low: 35.0,
            high: 45.0,
        },
        samples: 2000,
        noise_std: 0.02,
        seed: 4,
    };
    let data_c = exp.run().expect("die experiment");
    let (est, val) = data_c.split_at(1600).expect("split inside the record");
    let s = N4sidSettings {
        block_rows: 10,
        ..N4sidSettings::default()
    };
    let ((basis, model), t) = timed(|| {
        let basis =
            SpatialBasis::estimate(&est, 8, ModeSelection::RelativeGain(1e-3)).expect("FIR basis");
        let model = identify_cd(&est, &val, &basis, &s).expect("identification of case c");
        (basis, model)
    });
    let f = &model.meta.fit_percent;
    println!(
        "(c) 49×245 N=2000 data basis (FIR 8 lags) + per-mode MOESP: {:8.3} s  modes {}  order {}  ψ min {:.2} % mean {:.2} %",
        t.as_secs_f64(),
        basis.modes(),
        model.meta.order,
        model.meta.min_fit(),
        f.iter().sum::<f64>() / f.len() as f64
    );
    let nominal = SpatialBasis::from_gain(
        &SpatialResponse::thesis_49().gr(),
        ModeSelection::RelativeGain(1e-3),
    )
    .expect("nominal basis");
    let (model, t) =
        timed(|| identify_cd(&est, &val, &nominal, &s).expect("identification of case c"));
    println!(
        "(c) 49×245 N=2000 nominal Gr basis + per-mode MOESP:        {:8.3} s  modes {}  order {}  ψ min {:.2} %",
        t.as_secs_f64(),
        nominal.modes(),
        model.meta.order,
        model.meta.min_fit()
    );
    let (full, t) = timed(|| model.to_full().expect("assembled model"));
    println!(
        "(c) assembling the full {}-state 49→245 model: {:.3} s",
        full.states(),
        t.as_secs_f64()
    );
}
