//! Identification timing and accuracy (issue "system identification maths", deliverable 5).
//!
//! Cases: (a) random 14-state 8×8 system, 2000 samples, 5 % output noise; (b) the thesis-size die
//! response (10 zones/lanes, edges removed → 8×8), 2000 samples; (c) 49 zones × 245 lanes,
//! 2000 samples, through the spatial modes. Writes the data of (a) and (b) and this
//! implementation's results as CSV under `target/ident-bench/` for `ident_compare.py`.
//!
//! Run: `cargo bench -p filmcd-core --bench ident_n4sid -- [--json] [--samples N]` (N runs per
//! case, default 3; the text reports the best, `--json` also the nearest-rank p50/p99/max).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use filmcd_bench::{BenchArgs, Percentiles};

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

/// Wall times of the runs of one case, s.
struct Timing(Vec<f64>);

impl Timing {
    fn best(&self) -> f64 {
        self.0.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// The case's JSON: its size and the percentiles of its runs.
    fn json(&self, case: &str, size: serde_json::Value) -> serde_json::Value {
        let p = Percentiles::of(&self.0);
        serde_json::json!({
            "case": case,
            "size": size,
            "samples": p.samples,
            "best": self.best(),
            "p50": p.p50,
            "p99": p.p99,
            "max": p.max,
        })
    }
}

fn timed<T>(repeats: usize, mut f: impl FnMut() -> T) -> (T, Timing) {
    let mut secs = Vec::with_capacity(repeats);
    let mut out = None;
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        let v = f();
        secs.push(t.elapsed().as_secs_f64());
        out = Some(v);
    }
    (
        out.unwrap_or_else(|| unreachable!("at least one run")),
        Timing(secs),
    )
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
    let args = BenchArgs::from_env("ident_n4sid [--json] [--samples N]", false);
    if args.pace_ms.is_some() {
        eprintln!("--pace-ms is not used by this bench");
        std::process::exit(2);
    }
    let repeats = args.samples.unwrap_or(3);
    let mut cases = Vec::new();
    // Workspace target dir (cargo runs benches from the package directory).
    let default_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/ident-bench");
    let dir = std::env::var("IDENT_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or(default_dir);
    let _ = std::fs::create_dir_all(&dir);
    args.say(format!("best of {repeats} runs; CSV in {}", dir.display()));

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
            let (id, t) = timed(repeats, || {
                identify(&est, &val, &s).expect("identification of case a")
            });
            let err = max_pole_error(&poles, &id.model.eigenvalues().unwrap_or_default());
            args.say(format!(
                "(a) 8×8 n=14 N=2000 {weighting:?} {order:?}: {:8.3} s  {}  max pole error {err:.2e}",
                t.best(),
                summary(&id)
            ));
            cases.push(t.json(
                &format!("(a) random 8x8 14 states, {weighting:?}, {order:?}"),
                serde_json::json!({"inputs": 8, "outputs": 8, "samples": 2000, "order": id.model.states()}),
            ));
            if weighting == Weighting::N4sid && matches!(order, OrderSelection::Fixed(_)) {
                write_case(&dir, "case_a", &data_a, 1500, &s, &id, t.best());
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
        let (id, t) = timed(repeats, || {
            identify(&est, &val, &s).expect("identification of case b")
        });
        args.say(format!(
            "(b) die 8×8 N=2000 N4sid {order:?}: {:8.3} s  {}",
            t.best(),
            summary(&id)
        ));
        cases.push(t.json(
            &format!("(b) die 8x8, N4sid, {order:?}"),
            serde_json::json!({"inputs": 8, "outputs": 8, "samples": 2000, "order": id.model.states()}),
        ));
        // The die model's true order is 8 (first order per lane, one traverse delay): compare there.
        if matches!(order, OrderSelection::Auto { .. }) {
            write_case(&dir, "case_b", &data_b, 1500, &s, &id, t.best());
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
    let ((basis, model), t) = timed(repeats, || {
        let basis =
            SpatialBasis::estimate(&est, 8, ModeSelection::RelativeGain(1e-3)).expect("FIR basis");
        let model = identify_cd(&est, &val, &basis, &s).expect("identification of case c");
        (basis, model)
    });
    let f = &model.meta.fit_percent;
    args.say(format!(
        "(c) 49×245 N=2000 data basis (FIR 8 lags) + per-mode MOESP: {:8.3} s  modes {}  order {}  ψ min {:.2} % mean {:.2} %",
        t.best(),
        basis.modes(),
        model.meta.order,
        model.meta.min_fit(),
        f.iter().sum::<f64>() / f.len() as f64
    ));
    cases.push(t.json(
        "(c) 49x245 data basis (FIR 8 lags) + per-mode MOESP",
        serde_json::json!({"zones": 49, "lanes": 245, "samples": 2000, "modes": basis.modes(), "order": model.meta.order}),
    ));
    let nominal = SpatialBasis::from_gain(
        &SpatialResponse::thesis_49().gr(),
        ModeSelection::RelativeGain(1e-3),
    )
    .expect("nominal basis");
    let (model, t) = timed(repeats, || {
        identify_cd(&est, &val, &nominal, &s).expect("identification of case c")
    });
    args.say(format!(
        "(c) 49×245 N=2000 nominal Gr basis + per-mode MOESP:        {:8.3} s  modes {}  order {}  ψ min {:.2} %",
        t.best(),
        nominal.modes(),
        model.meta.order,
        model.meta.min_fit()
    ));
    cases.push(t.json(
        "(c) 49x245 nominal Gr basis + per-mode MOESP",
        serde_json::json!({"zones": 49, "lanes": 245, "samples": 2000, "modes": nominal.modes(), "order": model.meta.order}),
    ));
    let (full, t) = timed(repeats, || model.to_full().expect("assembled model"));
    args.say(format!(
        "(c) assembling the full {}-state 49→245 model: {:.3} s",
        full.states(),
        t.best()
    ));
    cases.push(t.json(
        "(c) assembling the full 49->245 model",
        serde_json::json!({"zones": 49, "lanes": 245, "states": full.states()}),
    ));
    if args.json {
        let report = serde_json::json!({
            "bench": "ident_n4sid",
            "unit": "s",
            "runs_per_case": repeats,
            "statistic": "nearest-rank over the runs of each case; the text reports the best",
            "cases": cases,
        });
        println!("{report}");
    }
}
