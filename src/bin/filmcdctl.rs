//! `filmcdctl`: the operator's command line for a running filmcd (docs/control-socket.md).
//!
//! Exit codes: 0 success, 1 the runtime refused the request, 2 the socket is unreachable or
//! (for `top`) the terminal unusable (clap's own usage errors also exit with 2).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand};
use filmcd::control_socket::client::{Client, ClientError, Refusal};
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Style, Stylize};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Paragraph, Row, Table};
use ratatui::{DefaultTerminal, Frame};
use serde_json::{Value, json};

const DEFAULT_SOCKET: &str = "/run/filmcd/control.sock";

#[derive(Parser)]
#[command(name = "filmcdctl", version, about = "Operate a running filmcd line")]
struct Cli {
    /// Control socket path [default: $FILMCD_SOCKET or /run/filmcd/control.sock]
    #[arg(long, global = true)]
    socket: Option<PathBuf>,
    /// Print the raw JSON result instead of a table
    #[arg(long, global = true)]
    json: bool,
    /// Seconds to wait for an answer
    #[arg(long, global = true, default_value_t = 5.0)]
    timeout: f64,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Line id, state, controller, cycle, last traverse, alarms
    Status,
    /// Per-task timing of the cycle scheduler
    Stats,
    /// Mode, setpoints and availability of every zone
    Zones,
    /// Latest lane and zone profile with statistics
    Profile,
    /// The fault monitor's recent residuals per traverse (gauge and every bolt)
    Fdd,
    /// Put zones in manual (zones are 1-based: 7, 3-9 or 1,4-6), optionally with a setpoint
    Manual {
        zones: String,
        #[arg(long)]
        setpoint: Option<f64>,
    },
    /// Put zones back under automatic control
    Auto { zones: String },
    /// Set the manual setpoint (% heater power) of manual zones
    Setpoint { zones: String, pct: f64 },
    /// Choose the controller: industrial, imc or observer
    Controller { name: String },
    /// Freeze all setpoints
    Hold,
    /// Release a hold
    Resume,
    /// Active and unacknowledged alarms
    Alarms,
    /// Acknowledge an alarm by name, or all
    Ack {
        alarm: String,
        /// Only this zone of a zoned alarm (1-based)
        #[arg(long)]
        zone: Option<u64>,
    },
    /// Take an alarm off the list for a while (at most 24 h); it returns when the time is up
    Shelve {
        alarm: String,
        /// Only this zone of a zoned alarm (1-based)
        #[arg(long)]
        zone: Option<u64>,
        /// Minutes until the alarm returns
        #[arg(long = "for", value_name = "MINUTES")]
        minutes: u64,
    },
    /// End a shelve before its time
    Unshelve {
        alarm: String,
        #[arg(long)]
        zone: Option<u64>,
    },
    /// Product recipes (grades): list them, show one, or load one (engineers)
    Recipe {
        #[command(subcommand)]
        action: RecipeCmd,
    },
    /// Stream traverse summaries and alarm events (one JSON object per line)
    Subscribe,
    /// Rows kept by the historian in a time window, oldest first, every page fetched in turn.
    /// Times: RFC 3339 (2026-12-17T09:30:00Z), milliseconds since 1970, now, or -90m / -2h / -7d.
    History {
        #[arg(long, allow_hyphen_values = true)]
        from: String,
        #[arg(long, default_value = "now", allow_hyphen_values = true)]
        to: String,
        /// profile, stats, setpoints, alarms or audit
        #[arg(long)]
        what: String,
        /// Only this zone (1-based): profile, setpoints, alarms
        #[arg(long)]
        zone: Option<u64>,
        /// One CSV table, arrays spread over numbered columns (sent_pct_1, …)
        #[arg(long, conflicts_with = "json")]
        csv: bool,
        /// Stop after this many rows
        #[arg(long)]
        max_rows: Option<u64>,
    },
    /// Live view refreshing in place (q, Esc or Ctrl-C to quit)
    Top {
        #[arg(long, default_value_t = 1.0)]
        interval: f64,
    },
}

enum Failure {
    Refused(Refusal),
    Unreachable(ClientError),
    Terminal(std::io::Error),
}

impl From<ClientError> for Failure {
    fn from(e: ClientError) -> Self {
        Failure::Unreachable(e)
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let path = cli
        .socket
        .clone()
        .or_else(|| std::env::var_os("FILMCD_SOCKET").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from(DEFAULT_SOCKET));
    let timeout = Duration::from_secs_f64(if cli.timeout.is_finite() && cli.timeout > 0.0 {
        cli.timeout
    } else {
        5.0
    });
    match run(&cli, &path, timeout) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Refused(r)) => {
            eprintln!("filmcdctl: refused ({}): {}", r.code, r.message);
            ExitCode::from(1)
        }
        Err(Failure::Unreachable(e)) => {
            eprintln!("filmcdctl: {}: {e}", path.display());
            ExitCode::from(2)
        }
        Err(Failure::Terminal(e)) => {
            eprintln!("filmcdctl: terminal: {e}");
            ExitCode::from(2)
        }
    }
}

fn ask(c: &mut Client, req: Value) -> Result<Value, Failure> {
    c.request(&req)?.map_err(Failure::Refused)
}

fn run(cli: &Cli, path: &std::path::Path, timeout: Duration) -> Result<(), Failure> {
    let mut c = Client::connect(path, timeout)?;
    let out = |v: &Value, table: fn(&Value) -> String| {
        if cli.json {
            println!("{v}")
        } else {
            print!("{}", table(v))
        }
    };
    match &cli.cmd {
        Cmd::Status => out(&ask(&mut c, json!({"cmd": "status"}))?, status_table),
        Cmd::Stats => out(&ask(&mut c, json!({"cmd": "stats"}))?, stats_table),
        Cmd::Zones => out(&ask(&mut c, json!({"cmd": "zones"}))?, zones_table),
        Cmd::Profile => out(&ask(&mut c, json!({"cmd": "profile"}))?, profile_table),
        Cmd::Alarms => out(&ask(&mut c, json!({"cmd": "alarms"}))?, alarms_table),
        Cmd::Fdd => out(&ask(&mut c, json!({"cmd": "fdd"}))?, fdd_table),
        Cmd::Ack { alarm, zone } => out(
            &ask(
                &mut c,
                json!({"cmd": "ack-alarm", "alarm": alarm, "zone": zone}),
            )?,
            applied,
        ),
        Cmd::Shelve {
            alarm,
            zone,
            minutes,
        } => out(
            &ask(
                &mut c,
                json!({"cmd": "shelve-alarm", "alarm": alarm, "zone": zone, "minutes": minutes}),
            )?,
            applied,
        ),
        Cmd::Unshelve { alarm, zone } => out(
            &ask(
                &mut c,
                json!({"cmd": "unshelve-alarm", "alarm": alarm, "zone": zone}),
            )?,
            applied,
        ),
        Cmd::Manual { zones, setpoint } => {
            out(
                &ask(
                    &mut c,
                    json!({"cmd": "set-zone-mode", "zones": zones, "mode": "manual"}),
                )?,
                applied,
            );
            if let Some(pct) = setpoint {
                let r = ask(
                    &mut c,
                    json!({"cmd": "set-zone-setpoint", "zones": zones, "setpoint_pct": pct}),
                )?;
                out(&r, applied);
            }
        }
        Cmd::Auto { zones } => out(
            &ask(
                &mut c,
                json!({"cmd": "set-zone-mode", "zones": zones, "mode": "auto"}),
            )?,
            applied,
        ),
        Cmd::Setpoint { zones, pct } => out(
            &ask(
                &mut c,
                json!({"cmd": "set-zone-setpoint", "zones": zones, "setpoint_pct": pct}),
            )?,
            applied,
        ),
        Cmd::Controller { name } => out(
            &ask(&mut c, json!({"cmd": "set-controller", "controller": name}))?,
            applied,
        ),
        Cmd::Recipe { action } => match action {
            RecipeCmd::List => out(&ask(&mut c, json!({"cmd": "recipes"}))?, recipes_table),
            RecipeCmd::Show { name } => out(
                &ask(&mut c, json!({"cmd": "recipe", "name": name}))?,
                recipe_table,
            ),
            RecipeCmd::Load { name } => out(
                &ask(&mut c, json!({"cmd": "load-recipe", "name": name}))?,
                |v| {
                    format!(
                        "recipe {}: applied at cycle {}\n",
                        text(&v["recipe"]),
                        text(&v["cycle"])
                    )
                },
            ),
        },
        Cmd::Hold => out(&ask(&mut c, json!({"cmd": "hold"}))?, applied),
        Cmd::Resume => out(&ask(&mut c, json!({"cmd": "resume"}))?, applied),
        Cmd::Subscribe => {
            let c2 = Client::connect(path, Duration::from_secs(3600 * 24))?;
            drop(c);
            let mut c = c2;
            ask(&mut c, json!({"cmd": "subscribe"}))?;
            loop {
                println!("{}", c.read_line()?);
            }
        }
        Cmd::History {
            from,
            to,
            what,
            zone,
            csv,
            max_rows,
        } => {
            let format = match (cli.json, *csv) {
                (true, _) => Format::Json,
                (_, true) => Format::Csv,
                _ => Format::Table,
            };
            let mut req = json!({"cmd": "history", "from": from, "to": to, "what": what});
            if let Some(z) = zone {
                req["zone"] = json!(z);
            }
            history(&mut c, req, format, max_rows.unwrap_or(u64::MAX))?;
        }
        Cmd::Top { interval } => {
            let every = Duration::from_secs_f64(if interval.is_finite() && *interval >= 0.1 {
                *interval
            } else {
                1.0
            });
            let mut term = ratatui::try_init().map_err(Failure::Terminal)?;
            let shown = top(&mut c, &mut term, every);
            ratatui::restore();
            shown?;
        }
    }
    Ok(())
}

#[derive(clap::Subcommand, Debug)]
enum RecipeCmd {
    /// The line's recipes and the one in force
    List,
    /// One recipe, with its target profile
    Show { name: String },
    /// Load a recipe at the next traverse (engineers; audited)
    Load { name: String },
}

fn recipes_table(v: &Value) -> String {
    let loaded = v["loaded"].as_str();
    let mut s = String::new();
    for r in v["recipes"].as_array().cloned().unwrap_or_default() {
        let name = text(&r["name"]);
        let mark = if loaded == r["name"].as_str() {
            "*"
        } else {
            " "
        };
        s += &format!(
            "{mark} {name}\t{}\tlimits {}–{} %\ttarget {}\t{}\n",
            text(&r["controller"]),
            text(&r["setpoint_min_pct"]),
            text(&r["setpoint_max_pct"]),
            text(&r["target"]),
            text(&r["description"]),
        );
    }
    if s.is_empty() {
        s = "no recipes ([recipes] dir)\n".into();
    }
    s
}

fn recipe_table(v: &Value) -> String {
    let lanes: Vec<String> = v["target_pct"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|x| format!("{:.3}", x.as_f64().unwrap_or(f64::NAN)))
                .collect()
        })
        .unwrap_or_default();
    format!(
        "{}: {}\nfile {}\ncontroller {}\nlimits {}–{} %\ntarget {} (% per lane): {}\n",
        text(&v["name"]),
        text(&v["description"]),
        text(&v["file"]),
        text(&v["controller"]),
        text(&v["setpoint_min_pct"]),
        text(&v["setpoint_max_pct"]),
        text(&v["target"]),
        lanes.join(" ")
    )
}

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Table,
    Json,
    Csv,
}

/// Fetches page after page, printing each as it comes (memory stays one page).
fn history(c: &mut Client, mut req: Value, format: Format, max_rows: u64) -> Result<(), Failure> {
    let mut printed = 0u64;
    let mut header = None;
    loop {
        let page = ask(c, req.clone())?;
        let columns: Vec<String> = page["columns"]
            .as_array()
            .map(|a| a.iter().map(text).collect())
            .unwrap_or_default();
        let rows = page["rows"].as_array().cloned().unwrap_or_default();
        for row in rows {
            if printed >= max_rows {
                return Ok(());
            }
            let cells = row.as_array().cloned().unwrap_or_default();
            match format {
                Format::Json => {
                    let obj: serde_json::Map<String, Value> =
                        columns.iter().cloned().zip(cells).collect();
                    println!("{}", Value::Object(obj));
                }
                Format::Csv => {
                    if header.is_none() {
                        let h = csv_header(&columns, &cells);
                        println!("{h}");
                        header = Some(h);
                    }
                    println!("{}", csv_row(&cells));
                }
                Format::Table => {
                    if header.is_none() {
                        let h = columns.join("\t");
                        println!("{h}");
                        header = Some(h);
                    }
                    let shown: Vec<String> = cells.iter().map(cell_text).collect();
                    println!("{}", shown.join("\t"));
                }
            }
            printed += 1;
        }
        match page["next"].as_str() {
            Some(next) => req["after"] = json!(next),
            None => return Ok(()),
        }
    }
}

/// An array's column spread over `name_1 … name_n` (1-based, as lanes and zones are counted).
fn csv_header(columns: &[String], first: &[Value]) -> String {
    let mut h = Vec::new();
    for (name, v) in columns.iter().zip(first) {
        match v.as_array() {
            Some(a) => h.extend((1..=a.len()).map(|i| format!("{name}_{i}"))),
            None => h.push(name.clone()),
        }
    }
    h.join(",")
}

fn csv_row(cells: &[Value]) -> String {
    let mut out = Vec::new();
    for v in cells {
        match v.as_array() {
            Some(a) => out.extend(a.iter().map(csv_cell)),
            None => out.push(csv_cell(v)),
        }
    }
    out.join(",")
}

fn csv_cell(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::String(s) if s.contains([',', '"', '\n']) => {
            format!("\"{}\"", s.replace('"', "\"\""))
        }
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn cell_text(v: &Value) -> String {
    match v {
        Value::Array(a) => format!("[{} values]", a.len()),
        Value::Null => "-".into(),
        other => text(other),
    }
}

/// Redraws status and zones every `every` until a quit key.
fn top(c: &mut Client, term: &mut DefaultTerminal, every: Duration) -> Result<(), Failure> {
    loop {
        let s = ask(c, json!({"cmd": "status"}))?;
        let z = ask(c, json!({"cmd": "zones"})).ok();
        term.draw(|f| draw_top(f, &s, z.as_ref()))
            .map_err(Failure::Terminal)?;
        if quit_within(every).map_err(Failure::Terminal)? {
            return Ok(());
        }
    }
}

/// Waits up to `d` for input; true for q, Esc or Ctrl-C (raw mode makes Ctrl-C a key, not a
/// signal). A resize ends the wait early so the screen is redrawn at its new size.
fn quit_within(d: Duration) -> std::io::Result<bool> {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
    let until = Instant::now() + d;
    loop {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() || !event::poll(left)? {
            return Ok(false);
        }
        match event::read()? {
            Event::Key(k) if k.kind == KeyEventKind::Press => {
                let ctrl_c =
                    k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
                if ctrl_c || matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) {
                    return Ok(true);
                }
            }
            Event::Resize(..) => return Ok(false),
            _ => {}
        }
    }
}

/// One `top` frame: the status rows in a box, the zone table below it.
fn draw_top(f: &mut Frame, status: &Value, zones: Option<&Value>) {
    let rows = status_rows(status);
    let [head, body] = Layout::vertical([
        Constraint::Length(rows.len() as u16 + 2),
        Constraint::Min(0),
    ])
    .areas(f.area());
    let lines: Vec<Line> = rows
        .into_iter()
        .map(|(k, v)| Line::from(vec![Span::from(format!("{k:<15} ")).bold(), Span::from(v)]))
        .collect();
    f.render_widget(
        Paragraph::new(lines).block(Block::bordered().title(" filmcd ")),
        head,
    );
    let Some(z) = zones else {
        return;
    };
    let holding = z["holding"] == Value::Bool(true);
    let mut title = Line::from(format!(" {} ", limits_text(z)));
    if holding {
        title.push_span(Span::from("HOLDING ").red().bold());
    }
    let header = Row::new(ZONE_COLUMNS).style(Style::new().bold());
    let table_rows = z["zones"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|zone| Row::new(zone_cells(zone)));
    let widths = [4, 6, 8, 8, 8, 8, 9].map(Constraint::Length);
    f.render_widget(
        Table::new(table_rows, widths)
            .header(header)
            .block(Block::bordered().title(title)),
        body,
    );
}

fn text(v: &Value) -> String {
    match v {
        Value::Null => "-".into(),
        Value::String(s) => s.clone(),
        Value::Number(n) => match n.as_f64() {
            Some(f) if n.is_f64() => format!("{f:.2}"),
            _ => n.to_string(),
        },
        Value::Array(a) if a.is_empty() => "none".into(),
        Value::Array(a) => a.iter().map(text).collect::<Vec<_>>().join(", "),
        other => other.to_string(),
    }
}

fn status_table(v: &Value) -> String {
    status_rows(v)
        .iter()
        .map(|(k, v)| format!("{k:<15} {v}\n"))
        .collect()
}

fn status_rows(v: &Value) -> Vec<(&'static str, String)> {
    let t = &v["last_traverse"];
    let mut rows = vec![
        ("line", text(&v["line_id"])),
        ("state", text(&v["state"])),
        (
            "controller",
            format!(
                "{} (steps {}, held {})",
                text(&v["controller"]),
                text(&v["controller_steps"]),
                text(&v["controller_held"])
            ),
        ),
        (
            "zones",
            format!(
                "{} ({} auto, {} manual)",
                text(&v["zones"]),
                text(&v["auto_zones"]),
                text(&v["manual_zones"])
            ),
        ),
        (
            "cycle",
            format!(
                "{} ({} ms since it advanced)",
                text(&v["cycle"]),
                text(&v["ms_since_cycle_advanced"])
            ),
        ),
        (
            "last traverse",
            format!(
                "{} (valid {}, {} profiles)",
                text(&t["traverse"]),
                text(&t["valid"]),
                text(&t["profiles"])
            ),
        ),
        ("alarms", text(&v["alarms"])),
        ("unacknowledged", text(&v["unacknowledged_alarms"])),
    ];
    let sp = &v["services"]["sparkplug"];
    if sp.is_object() {
        rows.push((
            "sparkplug",
            format!(
                "{} (bdSeq {}, {} published, {} dropped, {} reconnects)",
                if sp["connected"] == true {
                    "connected"
                } else {
                    "disconnected"
                },
                text(&sp["bd_seq"]),
                text(&sp["published"]),
                text(&sp["dropped"]),
                text(&sp["reconnects"])
            ),
        ));
    }
    rows
}

const ZONE_COLUMNS: [&str; 7] = [
    "zone",
    "mode",
    "manual%",
    "target%",
    "sent%",
    "applied%",
    "available",
];

fn limits_text(v: &Value) -> String {
    format!(
        "limits {}–{} %",
        text(&v["limits"]["min_pct"]),
        text(&v["limits"]["max_pct"])
    )
}

fn zone_cells(z: &Value) -> [String; 7] {
    [
        text(&z["zone"]),
        text(&z["mode"]),
        text(&z["manual_pct"]),
        text(&z["target_pct"]),
        text(&z["sent_pct"]),
        text(&z["applied_pct"]),
        if z["available"] == Value::Bool(true) {
            "yes"
        } else {
            "NO"
        }
        .into(),
    ]
}

fn zones_table(v: &Value) -> String {
    let row = |c: &[String; 7]| {
        format!(
            "{:>4}  {:<6}  {:>8}  {:>8}  {:>8}  {:>8}  {}\n",
            c[0], c[1], c[2], c[3], c[4], c[5], c[6]
        )
    };
    let mut s = format!(
        "{}{}\n",
        limits_text(v),
        if v["holding"] == Value::Bool(true) {
            "   HOLDING"
        } else {
            ""
        }
    );
    s.push_str(&row(&ZONE_COLUMNS.map(String::from)));
    for z in v["zones"].as_array().into_iter().flatten() {
        s.push_str(&row(&zone_cells(z)));
    }
    s
}

fn stats_table(v: &Value) -> String {
    let mut s = format!(
        "cycles {}  overruns {}  safe state {}  cycle execution mean {} µs p99 {} µs max {} µs\n",
        text(&v["cycles"]),
        text(&v["overruns"]),
        text(&v["safe_state"]),
        text(&v["cycle_execution"]["mean_us"]),
        text(&v["cycle_execution"]["p99_us"]),
        text(&v["cycle_execution"]["max_us"])
    );
    s.push_str(&format!(
        "{:<13} {:>10} {:>9} {:>10} {:>10} {:>10} {:>12}\n",
        "task", "runs", "overruns", "mean µs", "p99 µs", "max µs", "start p99 µs"
    ));
    for t in v["tasks"].as_array().into_iter().flatten() {
        s.push_str(&format!(
            "{:<13} {:>10} {:>9} {:>10} {:>10} {:>10} {:>12}\n",
            text(&t["task"]),
            text(&t["runs"]),
            text(&t["budget_overruns"]),
            text(&t["execution"]["mean_us"]),
            text(&t["execution"]["p99_us"]),
            text(&t["execution"]["max_us"]),
            text(&t["start_latency"]["p99_us"])
        ));
    }
    s
}

fn profile_table(v: &Value) -> String {
    let st = &v["stats"];
    let mut s = format!(
        "traverse {}  valid {}  mean {} µm  2σ raw {} %  filtered {} %  range {} %\n",
        text(&v["traverse"]),
        text(&v["valid"]),
        text(&st["mean_um"]),
        text(&st["raw_2sigma_pct"]),
        text(&st["filtered_2sigma_pct"]),
        text(&st["range_pct"])
    );
    s.push_str("zone profile (% deviation):\n");
    for (i, z) in v["zone_pct"].as_array().into_iter().flatten().enumerate() {
        s.push_str(&format!(
            "{:>4} {:>8}{}",
            i + 1,
            text(z),
            if i % 6 == 5 { "\n" } else { "   " }
        ));
    }
    s.push('\n');
    s
}

fn alarms_table(v: &Value) -> String {
    let list = v["alarms"].as_array().cloned().unwrap_or_default();
    if list.is_empty() {
        return "no alarms\n".into();
    }
    let mut s = format!(
        "{:<26} {:>4} {:<8} {:<24} {:<8} {:<13} {}\n",
        "alarm", "zone", "priority", "state", "active", "acknowledged", "first raised (cycle)"
    );
    for a in list {
        s.push_str(&format!(
            "{:<26} {:>4} {:<8} {:<24} {:<8} {:<13} {}\n",
            text(&a["alarm"]),
            text(&a["zone"]),
            text(&a["priority"]),
            text(&a["state"]),
            text(&a["active"]),
            text(&a["acknowledged"]),
            text(&a["first_raised_cycle"])
        ));
        if a.get("residual").is_some() {
            s.push_str(&format!(
                "    residual {} (centre {}, limit {}, ratio {})\n",
                text(&a["residual"]),
                text(&a["threshold"]["centre"]),
                text(&a["threshold"]["limit"]),
                text(&a["ratio"])
            ));
        }
    }
    s
}

/// One line per evaluated traverse: the diagnosis, the gauge's ratio and the largest bolt's.
fn fdd_table(v: &Value) -> String {
    let list = v["evaluations"].as_array().cloned().unwrap_or_default();
    if list.is_empty() {
        return "no evaluations yet\n".into();
    }
    let mut s = format!(
        "{:>9} {:>6} {:<22} {:>11} {:>16}\n",
        "traverse", "ready", "diagnosis", "gauge ratio", "largest bolt"
    );
    for e in list {
        let diagnosis = match e["diagnosis"].as_object() {
            None => "-".to_string(),
            Some(d) if d["zone"].is_null() => text(&d["alarm"]),
            Some(d) => format!("{} zone {}", text(&d["alarm"]), text(&d["zone"])),
        };
        let (zone, ratio) = e["bolts"]
            .as_array()
            .into_iter()
            .flatten()
            .enumerate()
            .map(|(z, b)| (z + 1, b["ratio"].as_f64().unwrap_or(0.0)))
            .fold((0, 0.0), |best, x| if x.1 > best.1 { x } else { best });
        s.push_str(&format!(
            "{:>9} {:>6} {:<22} {:>11.3} {:>10.3} (zone {zone})\n",
            text(&e["traverse"]),
            text(&e["ready"]),
            diagnosis,
            e["gauge"]["ratio"].as_f64().unwrap_or(0.0),
            ratio
        ));
    }
    s
}

/// One line per effect: "zones 3-9: applied at cycle 1234".
fn applied(v: &Value) -> String {
    if let Some(list) = v["applied"].as_array() {
        return list
            .iter()
            .map(|a| {
                format!(
                    "zones {}: applied at cycle {}\n",
                    text(&a["zones"]),
                    text(&a["cycle"])
                )
            })
            .collect();
    }
    if let Some(list) = v["acknowledged"].as_array() {
        return format!("acknowledged: {}\n", text(&Value::Array(list.clone())));
    }
    for key in ["shelved", "unshelved"] {
        if let Some(list) = v[key].as_array() {
            return list
                .iter()
                .map(|a| match &a["zone"] {
                    Value::Null => format!("{}: {key}\n", text(&a["alarm"])),
                    z => format!("{} zone {}: {key}\n", text(&a["alarm"]), text(z)),
                })
                .collect();
        }
    }
    match (&v["controller"], &v["cycle"]) {
        (Value::String(c), cycle) => format!("controller {c}: applied at cycle {}\n", text(cycle)),
        (_, cycle) => format!("applied at cycle {}\n", text(cycle)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;

    #[test]
    fn top_frame_shows_status_and_zones() {
        let status = json!({
            "line_id": "line-7", "state": "running", "controller": "imc",
            "controller_steps": 12, "controller_held": 0, "zones": 2, "auto_zones": 1,
            "manual_zones": 1, "cycle": 4711, "ms_since_cycle_advanced": 3,
            "last_traverse": {"traverse": 9, "valid": true, "profiles": 8},
            "alarms": ["gauge-stale"], "unacknowledged_alarms": [],
        });
        let zones = json!({
            "limits": {"min_pct": 5.0, "max_pct": 95.0}, "holding": true,
            "zones": [
                {"zone": 1, "mode": "auto", "manual_pct": null, "target_pct": 51.25,
                 "sent_pct": 51.25, "applied_pct": 50.5, "available": true},
                {"zone": 2, "mode": "manual", "manual_pct": 48.5, "target_pct": null,
                 "sent_pct": 48.5, "applied_pct": 48.5, "available": false},
            ],
        });
        let mut term = Terminal::new(TestBackend::new(90, 20)).unwrap();
        term.draw(|f| draw_top(f, &status, Some(&zones))).unwrap();
        let buf = term.backend().buffer();
        let screen: Vec<String> = (0..buf.area.height)
            .map(|y| (0..buf.area.width).map(|x| buf[(x, y)].symbol()).collect())
            .collect();
        let all = screen.join("\n");
        for want in [
            "line            line-7",
            "controller      imc (steps 12, held 0)",
            "cycle           4711 (3 ms since it advanced)",
            "last traverse   9 (valid true, 8 profiles)",
            "alarms          gauge-stale",
            "unacknowledged  none",
            "limits 5.00–95.00 %",
            "HOLDING",
            "applied%",
        ] {
            assert!(all.contains(want), "{want:?} missing from\n{all}");
        }
        let zone2 = screen
            .iter()
            .find(|l| l.contains("manual") && l.contains("48.50"))
            .unwrap_or_else(|| panic!("no row for zone 2 in\n{all}"));
        assert!(zone2.contains("NO") && zone2.contains(" - "), "{zone2}");
    }
}
