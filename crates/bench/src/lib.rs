//! What the benches of `filmcd` and `filmcd-core` share: one quantile rule, so every table in
//! BENCHMARKS.md (and `benches/run-core-benches.sh`'s awk over cyclictest) means the same by p99;
//! the summary of repeated runs, the cost-growth fit and the common command-line flags.

/// Nearest-rank quantile of ascending `sorted` values: the smallest value with at least `q` of
/// the samples at or below it (rank ⌈q·n⌉, at least 1). `q` = 1 gives the maximum. NaN for
/// no samples.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// Nanosecond timings as ascending microseconds, ready for [`quantile`].
pub fn sorted_us(ns: &[u64]) -> Vec<f64> {
    let mut us: Vec<f64> = ns.iter().map(|&n| n as f64 / 1e3).collect();
    us.sort_by(f64::total_cmp);
    us
}

/// CPU time the calling thread has run, s (`CLOCK_THREAD_CPUTIME_ID`): unlike the wall clock it
/// does not count the time another process held the CPU. NaN if the clock is unavailable.
pub fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc == 0 {
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    } else {
        f64::NAN
    }
}

/// Nearest-rank p50, p99 and maximum of one set of timings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Percentiles {
    /// Number of timings.
    pub samples: usize,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest timing.
    pub max: f64,
}

impl Percentiles {
    /// The percentiles of `values` (any order).
    pub fn of(values: &[f64]) -> Self {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        Self {
            samples: v.len(),
            p50: quantile(&v, 0.5),
            p99: quantile(&v, 0.99),
            max: quantile(&v, 1.0),
        }
    }
}

/// Repetitions of one timing run. The figure is the median over the repetitions of each one's
/// p50 and p99: a stall of the shared machine that hits fewer than half of them does not move
/// it, where it would dominate a pooled p99. The pooled percentiles (all samples together) are
/// kept to be reported beside it.
#[derive(Debug, Clone, PartialEq)]
pub struct Repeated {
    /// Each repetition's percentiles.
    pub reps: Vec<Percentiles>,
    /// Median over repetitions of their p50.
    pub p50: f64,
    /// Median over repetitions of their p99.
    pub p99: f64,
    /// All repetitions' samples together.
    pub pooled: Percentiles,
}

impl Repeated {
    /// Summarises one vector of timings per repetition.
    pub fn of(runs: &[Vec<f64>]) -> Self {
        let reps: Vec<Percentiles> = runs.iter().map(|r| Percentiles::of(r)).collect();
        let all: Vec<f64> = runs.iter().flatten().copied().collect();
        Self {
            p50: median(reps.iter().map(|p| p.p50).collect()),
            p99: median(reps.iter().map(|p| p.p99).collect()),
            pooled: Percentiles::of(&all),
            reps,
        }
    }
}

/// Median, the mean of the middle two for an even count (as `benches/run-core-benches.sh`);
/// NaN for none.
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Least-squares slope of ln y against ln x: the exponent k of a cost growing as x^k.
/// NaN for fewer than two points or equal x.
pub fn loglog_slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len()) as f64;
    let lx: Vec<f64> = x.iter().map(|v| v.ln()).collect();
    let ly: Vec<f64> = y.iter().map(|v| v.ln()).collect();
    let (mx, my) = (lx.iter().sum::<f64>() / n, ly.iter().sum::<f64>() / n);
    let sxy: f64 = lx.iter().zip(&ly).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = lx.iter().map(|a| (a - mx) * (a - mx)).sum();
    if n < 2.0 || sxx == 0.0 {
        f64::NAN
    } else {
        sxy / sxx
    }
}

/// Zone counts of the cost-growth sweep (`--sweep`); lanes are 5 × zones, as on the thesis line.
pub const SWEEP_ZONES: [usize; 4] = [49, 100, 200, 300];

/// Command-line flags common to the filmcd-core benches (run as `cargo bench … -- [flags]`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BenchArgs {
    /// `--json`: print one JSON object of the figures on stdout (the text goes to stderr).
    pub json: bool,
    /// `--sweep`: time every size of [`SWEEP_ZONES`] and fit the cost exponent.
    pub sweep: bool,
    /// `--samples N`: timed samples per repetition.
    pub samples: Option<usize>,
    /// `--reps R`: repetitions.
    pub reps: Option<usize>,
    /// `--pace-ms T`: idle time between timed steps, ms (benches of periodic work).
    pub pace_ms: Option<f64>,
}

impl BenchArgs {
    /// Parses `args` (without the program name); `--bench`, which cargo passes to benches
    /// without the libtest harness, is ignored. `sweep_ok`: whether this bench has a sweep.
    pub fn parse(args: impl IntoIterator<Item = String>, sweep_ok: bool) -> Result<Self, String> {
        let mut out = Self::default();
        let mut it = args.into_iter();
        while let Some(a) = it.next() {
            let mut count = |name: &str| -> Result<Option<usize>, String> {
                let v = it.next().ok_or(format!("{name} needs a value"))?;
                match v.parse::<usize>() {
                    Ok(n) if n >= 1 => Ok(Some(n)),
                    _ => Err(format!("{name} takes a whole number >= 1, got {v:?}")),
                }
            };
            match a.as_str() {
                "--bench" => {}
                "--json" => out.json = true,
                "--sweep" if sweep_ok => out.sweep = true,
                "--samples" => out.samples = count("--samples")?,
                "--reps" => out.reps = count("--reps")?,
                "--pace-ms" => {
                    let v = it.next().ok_or("--pace-ms needs a value")?;
                    match v.parse::<f64>() {
                        Ok(t) if (0.0..=1e3).contains(&t) => out.pace_ms = Some(t),
                        _ => return Err(format!("--pace-ms takes 0 to 1000 ms, got {v:?}")),
                    }
                }
                other => return Err(format!("unknown argument {other:?}")),
            }
        }
        Ok(out)
    }

    /// [`Self::parse`] of the process arguments; prints the error and `usage` and exits 2.
    pub fn from_env(usage: &str, sweep_ok: bool) -> Self {
        match Self::parse(std::env::args().skip(1), sweep_ok) {
            Ok(a) => a,
            Err(e) => {
                eprintln!("{e}\nusage: {usage}");
                std::process::exit(2);
            }
        }
    }

    /// Prints a line of the human-readable report: on stdout, or on stderr under `--json`.
    pub fn say(&self, line: impl std::fmt::Display) {
        if self.json {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v, 0.999), 100.0);
        assert_eq!(quantile(&v, 1.0), 100.0);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&[7.0, 9.0, 10.0], 0.5), 9.0);
        assert!(quantile(&[], 0.5).is_nan());
    }

    #[test]
    fn repetitions_take_the_median_and_pool_beside_it() {
        let runs = vec![
            vec![1.0, 2.0, 3.0],
            vec![10.0, 20.0, 30.0],
            vec![4.0, 5.0, 6.0],
        ];
        let r = Repeated::of(&runs);
        assert_eq!((r.p50, r.p99), (5.0, 6.0));
        assert_eq!(r.pooled.samples, 9);
        assert_eq!((r.pooled.p50, r.pooled.max), (5.0, 30.0));
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 2.5);
    }

    #[test]
    fn loglog_slope_recovers_the_exponent() {
        let x = [49.0, 100.0, 200.0, 300.0];
        let y: Vec<f64> = x.iter().map(|v: &f64| 3.0 * v.powf(1.7)).collect();
        assert!((loglog_slope(&x, &y) - 1.7).abs() < 1e-12);
        assert!(loglog_slope(&[1.0], &[1.0]).is_nan());
    }

    #[test]
    fn arguments() {
        let a = |v: &[&str], sweep| BenchArgs::parse(v.iter().map(|s| s.to_string()), sweep);
        let got = a(&["--bench", "--json", "--samples", "7", "--sweep"], true).unwrap();
        assert!(got.json && got.sweep && got.samples == Some(7) && got.reps.is_none());
        assert!(a(&["--sweep"], false).is_err());
        assert!(a(&["--reps", "0"], true).is_err());
        assert!(a(&["--samples"], true).is_err());
        assert!(a(&["--fast"], true).is_err());
        assert_eq!(a(&["--pace-ms", "0.5"], true).unwrap().pace_ms, Some(0.5));
        assert!(a(&["--pace-ms", "-1"], true).is_err());
    }

    #[test]
    fn microseconds_sorted() {
        assert_eq!(sorted_us(&[3000, 1000, 2500]), vec![1.0, 2.5, 3.0]);
    }
}
