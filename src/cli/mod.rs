//! Subcommands of `filmcd`. Exit codes: 0 success, 1 runtime failure, 2 invalid input (config,
//! recording, arguments).

pub mod demo;
pub mod design;
pub mod fdd;
pub mod ident;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use clap::{Parser, Subcommand};
use filmcd::config::RuntimeConfig;
use filmcd::ids::TaskId;
use filmcd::runtime::{self, RunOptions};

#[derive(Parser)]
#[command(
    name = "filmcd",
    version,
    about = "Cross-directional thickness control runtime for plastic film lines"
)]
struct Cli {
    /// Log lines on stderr as text or JSON objects (one per line), or sent to journald.
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum LogFormat {
    Text,
    Json,
    Journald,
}

// Parsed once per process: the size of the demo's arguments costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Cmd {
    /// Validate a runtime config file: prints `ok` (exit 0) or the error (exit 2).
    CheckConfig { file: PathBuf },
    /// Run the line tasks placed `local` in the config.
    Run {
        #[arg(long, default_value = "runtime-config/line.toml")]
        config: PathBuf,
        /// Record every external input for `filmcd replay`.
        #[arg(long)]
        record: Option<PathBuf>,
        /// Dump every published task output (for replay comparisons).
        #[arg(long)]
        dump: Option<PathBuf>,
        /// Log the timing statistics every this many seconds.
        #[arg(long)]
        stats_every: Option<f64>,
        /// Stop after this many cycles.
        #[arg(long)]
        max_cycles: Option<u64>,
        /// Advance in lockstep with `filmcd-plant --lockstep` on this tick block file instead of
        /// the wall clock (HIL in virtual time; every task local).
        #[arg(long)]
        lockstep: Option<PathBuf>,
    },
    /// Run one task in a process of its own (the runtime skips tasks placed `external`).
    Task {
        /// gauge-ingest, lane-map, control or bolt-writer.
        name: String,
        #[arg(long, default_value = "runtime-config/line.toml")]
        config: PathBuf,
    },
    /// Replay a recording through every task, unpaced, and dump every published output.
    Replay {
        recording: PathBuf,
        #[arg(long, default_value = "runtime-config/line.toml")]
        config: PathBuf,
        #[arg(long)]
        dump: PathBuf,
    },
    /// Write the DBC of the configured line's die-bolt CAN messages (every heater node).
    Dbc {
        #[arg(long, default_value = "runtime-config/line.toml")]
        config: PathBuf,
        /// Write here instead of standard output.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Close the loop on the simulated plant and report the CD 2σ achieved.
    Demo(demo::DemoArgs),
    /// Offline controller design: `design observer` writes the observer-based controller's
    /// gains (`[control.observer] design_file`).
    Design(design::DesignArgs),
    /// System identification: bump tests and PRBS experiments on the running line, N4SID.
    Ident(ident::IdentArgs),
    /// Export a historian database's traverses to a Parquet file (docs/historian.md).
    Export {
        /// The line's history database (`historian.path`).
        #[arg(long)]
        db: PathBuf,
        /// First time kept: RFC 3339, milliseconds since 1970, now, or -2h / -7d…; default the
        /// beginning.
        #[arg(long, allow_hyphen_values = true)]
        from: Option<String>,
        /// Last time kept, same forms; default now.
        #[arg(long, allow_hyphen_values = true)]
        to: Option<String>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Fault detection and diagnosis: design the monitor's residual generators, evaluate a
    /// recording against a design.
    Fdd(fdd::FddArgs),
    /// Add or replace a web HMI user; the password is read from standard input (one line).
    HmiUser {
        /// The users file (`hmi.users_file`); created if absent.
        #[arg(long)]
        users_file: PathBuf,
        #[arg(long)]
        name: String,
        /// viewer, operator or engineer.
        #[arg(long)]
        role: String,
    },
}

/// `filmcd hmi-user`: one line of stdin is the password, never an argument (argv is public).
fn hmi_user(file: &std::path::Path, name: &str, role: &str) -> ExitCode {
    let Some(role) = filmcd::hmi::users::parse_role(role) else {
        eprintln!("--role: must be viewer, operator or engineer, got {role:?}");
        return ExitCode::from(2);
    };
    let mut line = String::new();
    if let Err(e) = std::io::stdin().read_line(&mut line) {
        eprintln!("reading the password from stdin: {e}");
        return ExitCode::from(2);
    }
    let password = line.trim_end_matches(['\n', '\r']);
    if password.len() < 8 {
        eprintln!("the password must have at least 8 characters");
        return ExitCode::from(2);
    }
    match filmcd::hmi::users::set_user(file, name, role, password) {
        Ok(()) => {
            println!("{name} ({}) written to {}", role.name(), file.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{e}");
            ExitCode::from(2)
        }
    }
}

/// `filmcd export`: exit 2 for bad times or an unreadable database, 1 for a failed write.
fn export(
    db: &std::path::Path,
    from: Option<&str>,
    to: Option<&str>,
    out: &std::path::Path,
) -> ExitCode {
    use filmcd::clock::Clock;
    use filmcd::historian::{HistorianError, export, time};
    let now = filmcd::clock::MonotonicClock.utc();
    let parse = |key: &str, t: Option<&str>, default: u64| match t {
        None => Ok(default),
        Some(t) => time::parse(t, now).map_err(|e| format!("--{key}: {e}")),
    };
    let window = parse("from", from, 0).and_then(|f| Ok((f, parse("to", to, now)?)));
    let (from, to) = match window {
        Ok((f, t)) if f <= t => (f, t),
        Ok(_) => {
            eprintln!("--from: must not be later than --to");
            return ExitCode::from(2);
        }
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    match export::export(db, from, to, out) {
        Ok(x) => {
            println!(
                "exported {} traverses ({} lanes, {} zones) to {}",
                x.rows,
                x.lanes,
                x.zones,
                out.display()
            );
            ExitCode::SUCCESS
        }
        Err(e @ (HistorianError::Db { .. } | HistorianError::NewerSchema { .. })) => {
            eprintln!("{e}");
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}

/// What the HMI shows of the configured line.
fn line_facts(cfg: &RuntimeConfig) -> filmcd::hmi::LineFacts {
    filmcd::hmi::LineFacts {
        line_id: cfg.line_id.clone(),
        zones: cfg.zones,
        lanes: cfg.lanes,
        edge_zones: cfg.control.edge_zones,
        bending_limit_pct: cfg.control.imc.bending_limit_pct,
        setpoint_min_pct: cfg.writer.bolt.limits.min_pct,
        setpoint_max_pct: cfg.writer.bolt.limits.max_pct,
        controllers: filmcd_core::control::ControllerKind::ALL
            .iter()
            .map(|k| k.name())
            .collect(),
        recipes: cfg.recipes.iter().map(|r| r.name.clone()).collect(),
    }
}

/// Installs the log subscriber (filter from `RUST_LOG`, default `info`). Fails only for
/// journald when its socket cannot be reached: a service that was told to log there must not
/// run with its log silently lost.
fn init_tracing(format: LogFormat) -> anyhow::Result<()> {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    let logs = tracing_subscriber::registry().with(filter);
    let stderr = || tracing_subscriber::fmt::layer().with_writer(std::io::stderr);
    // A subscriber already set (only in tests) keeps its place.
    let _ = match format {
        LogFormat::Text => logs.with(stderr()).try_init(),
        LogFormat::Json => logs.with(stderr().json()).try_init(),
        LogFormat::Journald => {
            let journald = tracing_journald::layer().map_err(|e| {
                anyhow::anyhow!(
                    "--log-format journald: cannot reach journald at /run/systemd/journal/socket: {e}"
                )
            })?;
            logs.with(journald).try_init()
        }
    };
    Ok(())
}

fn load(file: &std::path::Path) -> Result<RuntimeConfig, ExitCode> {
    RuntimeConfig::load(file).map_err(|e| {
        eprintln!("{e}");
        ExitCode::from(2)
    })
}

fn stop_on_signals() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    Ok(stop)
}

/// Restores the operator state (zone modes, manual setpoints, controller) saved by the socket.
/// Never fails on a bad file (`persist::recover`): it starts from the previous copy
/// (`state-restored`) or from safe defaults (`state-lost`: every zone held at the heaters'
/// applied setpoints, the controller off until an operator resumes). Returns the start-up
/// alarms to raise.
fn restore(cfg: &RuntimeConfig, opts: &mut RunOptions) -> u64 {
    use filmcd::persist::Recovered;
    use filmcd_core::zone::ZoneMode;
    let Some(path) = cfg.socket.as_ref().and_then(|s| s.persist_path.clone()) else {
        return 0;
    };
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (state, events) = match filmcd::persist::recover(&path, &cfg.line_id, cfg.zones, now) {
        Recovered::Nothing => return 0,
        Recovered::Current(s) => (s, 0),
        Recovered::Previous {
            state,
            set_aside,
            reason,
        } => {
            tracing::error!(file = %path.display(), %reason, set_aside = ?set_aside, "operator state unusable; restored the previous copy");
            (state, filmcd::alarm::STATE_RESTORED.bit)
        }
        Recovered::Lost { set_aside, reason } => {
            tracing::error!(file = %path.display(), %reason, set_aside = ?set_aside, "operator state lost; every zone held, controller off until an operator resumes");
            opts.start.zones.hold = true;
            return filmcd::alarm::STATE_LOST.bit;
        }
    };
    opts.start.zones.manual = state
        .zone_modes
        .iter()
        .zip(&state.manual_pct)
        .map(|(m, v)| (*m == ZoneMode::Manual).then_some(*v))
        .collect();
    opts.start.controller = Some(state.controller);
    opts.start.recipe = state.recipe.as_ref().and_then(|name| {
        let i = cfg.recipes.iter().position(|r| &r.name == name);
        if i.is_none() {
            tracing::warn!(recipe = %name, "the recipe in force before the restart is gone from [recipes] dir: none loaded");
        }
        i
    });
    let manual = opts
        .start
        .zones
        .manual
        .iter()
        .filter(|m| m.is_some())
        .count();
    tracing::info!(file = %path.display(), manual_zones = manual, "operator state restored");
    events
}

/// `filmcd dbc`: the line's zone map as the writer uses it, as DBC text.
fn write_dbc(cfg: &RuntimeConfig, out: Option<&std::path::Path>) -> anyhow::Result<()> {
    let map = filmcd_core::wire::diebolt::ZoneMap::new(
        cfg.zones,
        usize::from(cfg.can.zones_per_node),
        cfg.can.first_node_id,
    )
    .map_err(|e| anyhow::anyhow!("{}: {}", e.key(), e.reason()))?;
    let text = filmcd_core::wire::dbc::dbc_for_line(&map, cfg.line_signals.plc);
    match out {
        Some(p) => std::fs::write(p, text)
            .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", p.display())),
        None => {
            print!("{text}");
            Ok(())
        }
    }
}

fn run(cfg: &RuntimeConfig, mut opts: RunOptions, stats_every: Option<f64>) -> anyhow::Result<()> {
    let stop = stop_on_signals()?;
    let mut historian = None;
    let mut socket = None;
    let mut hmi = None;
    let mut sparkplug = None;
    let mut opcua = None;
    let mut watchdog = None;
    if opts.only.is_none() {
        let start_events = restore(cfg, &mut opts);
        if let Some(hc) = &cfg.historian {
            historian = Some(filmcd::historian::spawn(hc, &cfg.line_id)?);
        }
        if let Some(sc) = &cfg.socket {
            let limits = sc.manual_limits;
            socket = Some(filmcd::control_socket::spawn(
                sc.clone(),
                cfg.line_id.clone(),
                cfg.zones,
                limits,
                start_events,
                historian.as_ref().map(|h| h.link()),
            )?);
        }
        if let (Some(hc), Some(gw)) = (&cfg.hmi, socket.as_ref().and_then(|s| s.gateway())) {
            let h = filmcd::hmi::spawn(hc, line_facts(cfg), gw)?;
            tracing::info!(url = %h.url(), "hmi serving");
            hmi = Some(h);
        }
        if let (Some(pc), Some(gw)) = (&cfg.sparkplug, socket.as_ref().and_then(|s| s.gateway())) {
            sparkplug = Some(filmcd::sparkplug::spawn(pc, &cfg.line_id, gw)?);
        }
        if let (Some(uc), Some(gw)) = (&cfg.opcua, socket.as_ref().and_then(|s| s.gateway())) {
            let shape = filmcd::opcua::LineShape {
                line_id: cfg.line_id.clone(),
                zones: cfg.zones,
                lanes: cfg.lanes,
            };
            let s = filmcd::opcua::spawn(uc, shape, gw)?;
            tracing::info!(addr = %s.local_addr(), "opcua serving");
            opcua = Some(s);
        }
        let (line, stop) = (cfg.line_id.clone(), stop.clone());
        watchdog = Some(std::thread::spawn(move || {
            filmcd::control_socket::notify::watchdog_thread(&line, &stop)
        }));
    }
    let every = match stats_every {
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => anyhow::bail!("--stats-every: must be a positive number of seconds, got {s}"),
        None => None,
    };
    let monitor = filmcd::monitor::spawn(cfg.line_id.clone(), every, stop.clone());
    let stats = runtime::run_live(cfg, &opts, stop.clone());
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = filmcd::control_socket::notify::stopping();
    let _ = monitor.join();
    if let Some(w) = watchdog {
        let _ = w.join();
    }
    drop(hmi);
    drop(opcua);
    // Before the socket: its DDEATH and NDEATH go out while the gateway still answers.
    drop(sparkplug);
    drop(socket);
    // After the socket: its last alarm and audit rows are still written.
    drop(historian);
    let stats = stats?;
    tracing::info!(
        cycles = stats.cycles,
        overruns = stats.overruns,
        latency_p99_us = stats.cycle_start_latency.p99_us,
        "stopped"
    );
    Ok(())
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(e) = init_tracing(cli.log_format) {
        eprintln!("error: {e:#}");
        return ExitCode::FAILURE;
    }
    let result = match cli.cmd {
        Cmd::CheckConfig { file } => {
            return match load(&file) {
                Ok(_) => {
                    println!("ok");
                    ExitCode::SUCCESS
                }
                Err(code) => code,
            };
        }
        Cmd::Run {
            config,
            record,
            dump,
            stats_every,
            max_cycles,
            lockstep,
        } => {
            let cfg = match load(&config) {
                Ok(c) => c,
                Err(code) => return code,
            };
            run(
                &cfg,
                RunOptions {
                    record,
                    dump,
                    max_cycles,
                    lockstep,
                    ..Default::default()
                },
                stats_every,
            )
        }
        Cmd::Dbc { config, out } => {
            let cfg = match load(&config) {
                Ok(c) => c,
                Err(code) => return code,
            };
            return match write_dbc(&cfg, out.as_deref()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("{e:#}");
                    ExitCode::FAILURE
                }
            };
        }
        Cmd::Task { name, config } => {
            let Some(id) = TaskId::from_name(&name) else {
                eprintln!(
                    "unknown task {name:?}: expected gauge-ingest, lane-map, control or bolt-writer"
                );
                return ExitCode::from(2);
            };
            let cfg = match load(&config) {
                Ok(c) => c,
                Err(code) => return code,
            };
            run(
                &cfg,
                RunOptions {
                    only: Some(id),
                    ..Default::default()
                },
                None,
            )
        }
        Cmd::Replay {
            recording,
            config,
            dump,
        } => {
            let cfg = match load(&config) {
                Ok(c) => c,
                Err(code) => return code,
            };
            match runtime::replay(&cfg, &recording, &dump) {
                Ok(r) => {
                    println!(
                        "replayed {} cycles, dumped {} samples{}",
                        r.cycles,
                        r.samples_dumped,
                        if r.records_lost_in_recording > 0 {
                            " (recording incomplete: replay is not exact)"
                        } else {
                            ""
                        }
                    );
                    Ok(())
                }
                Err(filmcd::runtime::RuntimeError::Recording(e)) => {
                    eprintln!("{e}");
                    return ExitCode::from(2);
                }
                Err(e) => Err(e.into()),
            }
        }
        Cmd::Demo(args) => demo::run(args),
        Cmd::Export { db, from, to, out } => {
            return export(&db, from.as_deref(), to.as_deref(), &out);
        }
        Cmd::Ident(args) => return ident::run(args),
        Cmd::Fdd(args) => return fdd::run(args),
        Cmd::Design(args) => return design::run(args),
        Cmd::HmiUser {
            users_file,
            name,
            role,
        } => return hmi_user(&users_file, &name, &role),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
