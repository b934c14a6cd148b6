//! filmcd-plant: the hardware-in-the-loop stand-in for the die-bolt heaters, the line and the
//! scanning gauge. Runs until SIGINT/SIGTERM or `--duration` process seconds.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use clap::Parser;
use filmcd_plant::process::{PlantSetup, RunOptions, run};

#[derive(Parser)]
#[command(
    name = "filmcd-plant",
    about = "filmcd HIL plant: heater nodes over cannelloni, line model, scanning gauge"
)]
struct Args {
    /// Plant config (e.g. runtime-config/plant-die-response.toml).
    #[arg(long, default_value = "runtime-config/plant-die-response.toml")]
    config: PathBuf,
    /// Scenario file injecting disturbances and faults.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// JSON-lines log of the true profile (for the demo and the HIL tests).
    #[arg(long)]
    truth_log: Option<PathBuf>,
    /// Stop after this many process seconds.
    #[arg(long)]
    duration: Option<f64>,
    /// Period of the plant loop, ms: wall time, or in lockstep the runtime's time.
    #[arg(long, default_value_t = 2.0)]
    tick_ms: f64,
    /// Seed of the gauge noise.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Only validate the config and scenario, then exit.
    #[arg(long)]
    check: bool,
    /// Step in lockstep with `filmcd run --lockstep` on a tick block created at this path
    /// (e.g. /dev/shm/line1.tick): as fast as the CPU allows, `--tick-ms` of runtime time a step.
    #[arg(long)]
    lockstep: Option<PathBuf>,
    /// Keep the plant's timing (how far behind wall time it fell) in this JSON file, written
    /// every second and at the end.
    #[arg(long)]
    status_file: Option<PathBuf>,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let setup = match PlantSetup::load(&args.config, args.scenario.as_deref()) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    if args.check {
        println!("ok");
        return ExitCode::SUCCESS;
    }
    if !(args.tick_ms.is_finite() && args.tick_ms > 0.0) {
        eprintln!("--tick-ms: must be a positive number, got {}", args.tick_ms);
        return ExitCode::from(2);
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, stop.clone()) {
            eprintln!("cannot install signal handler: {e}");
            return ExitCode::FAILURE;
        }
    }
    let opts = RunOptions {
        truth_log: args.truth_log,
        duration_s: args.duration,
        tick: Duration::from_secs_f64(args.tick_ms / 1e3),
        seed: args.seed,
        lockstep: args.lockstep,
        status_file: args.status_file,
    };
    match run(setup, opts, stop) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
