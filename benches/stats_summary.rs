//! What the timing statistics cost the cycle thread (src/stats/), on histograms filled like
//! a long run's: 10 histograms of `--samples` values spread over 2..2000 µs.
//!
//! Rows: the former summary (min, mean, p99, max of each of the 10 HDR histograms, as one cycle
//! paid every `stats_publish_every` cycles); the full refresh that remains for the end of a run
//! (`Scheduler::refresh_stats`); the one p99 refresh a stats cycle now pays; the copy of the 10
//! summaries a publication now pays.
//!
//! Run: `cargo bench -p filmcd --bench stats_summary -- --samples 100000 --reps 2000`

use std::hint::black_box;
use std::time::Instant;

use clap::Parser;
use filmcd::stats::{HISTOGRAMS, Timing};
use filmcd_bench::{quantile, sorted_us};
use hdrhistogram::Histogram;

/// xorshift64*: deterministic values without a dependency.
struct Values(u64);
impl Values {
    fn next_ns(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let r = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        // Log-uniform over 2 µs .. 2 ms: execution times and latencies of a loaded host.
        let f = (r >> 11) as f64 / (1u64 << 53) as f64;
        (2_000.0 * 1000f64.powf(f)) as u64
    }
}

/// `cargo bench -p filmcd --bench stats_summary -- [flags]`
#[derive(clap::Parser)]
struct Args {
    /// Values per histogram.
    #[arg(long, default_value_t = 100_000, value_parser = clap::value_parser!(u64).range(1..))]
    samples: u64,
    /// Timed repetitions of each row.
    #[arg(long, default_value_t = 2_000, value_parser = clap::value_parser!(u64).range(1..))]
    reps: u64,
    /// One JSON object of the figures on stdout (the table goes to stderr).
    #[arg(long)]
    json: bool,
    /// Passed by `cargo bench` to benches without the libtest harness.
    #[arg(long, hide = true)]
    bench: bool,
}

/// p50 and max of `reps` timings of `f`, in µs.
fn time(reps: usize, mut f: impl FnMut()) -> (f64, f64) {
    let ns: Vec<u64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_nanos() as u64
        })
        .collect();
    let us = sorted_us(&ns);
    (quantile(&us, 0.5), quantile(&us, 1.0))
}

fn main() -> anyhow::Result<()> {
    let Args {
        samples,
        reps,
        json,
        ..
    } = Args::parse();
    let reps = reps as usize;
    let mut values = Values(0x9E37_79B9_7F4A_7C15);
    let mut timings: Vec<Timing> = (0..HISTOGRAMS).map(|_| Timing::new()).collect();
    let mut former: Vec<Histogram<u64>> = (0..HISTOGRAMS)
        .map(|_| Histogram::new_with_bounds(1, 100_000_000_000, 2))
        .collect::<Result<_, _>>()?;
    for (t, h) in timings.iter_mut().zip(&mut former) {
        for _ in 0..samples {
            let v = values.next_ns();
            t.record(v);
            h.saturating_record(v);
        }
    }

    let old = time(reps, || {
        for h in &former {
            black_box((h.min(), h.mean(), h.value_at_quantile(0.99), h.max()));
        }
    });
    let full = time(reps, || {
        for t in timings.iter_mut() {
            t.refresh_p99();
            black_box(t.summary());
        }
    });
    let mut next = 0;
    let one = time(reps, || {
        timings[next].refresh_p99();
        next = (next + 1) % HISTOGRAMS;
    });
    let publication = time(reps, || {
        for t in &timings {
            black_box(t.summary());
        }
    });

    let say = |line: String| {
        if json {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
    };
    say(format!(
        "stats_summary: {HISTOGRAMS} histograms of {samples} samples, {reps} repetitions"
    ));
    say(String::new());
    say("| µs | p50 | max |".into());
    say("|---|---|---|".into());
    let row = |name: &str, (p50, max): (f64, f64)| say(format!("| {name} | {p50:.2} | {max:.2} |"));
    row(
        "former summary of all 10 (one cycle in stats_publish_every)",
        old,
    );
    row("full refresh of all 10 (end of run)", full);
    row("one p99 refresh (each of the 10 stats cycles)", one);
    row("publication: 10 summaries, no walk", publication);
    say(format!(
        "RESULT former_p50_us={:.2} full_p50_us={:.2} one_p50_us={:.2} one_max_us={:.2} \
         publication_p50_us={:.2}",
        old.0, full.0, one.0, one.1, publication.0
    ));
    if json {
        let fig = |(p50, max): (f64, f64)| serde_json::json!({ "p50": p50, "max": max });
        println!(
            "{}",
            serde_json::json!({
                "bench": "stats_summary",
                "unit": "us",
                "histograms": HISTOGRAMS,
                "samples": samples,
                "reps": reps,
                "statistic": "nearest-rank p50 and maximum over the repetitions",
                "former_summary": fig(old),
                "full_refresh": fig(full),
                "one_p99_refresh": fig(one),
                "publication": fig(publication),
            })
        );
    }
    Ok(())
}
