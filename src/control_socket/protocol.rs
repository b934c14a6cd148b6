//! The wire protocol: one JSON object per line each way (see docs/control-socket.md).
//!
//! A request is `{"cmd": "<name>", ...arguments, "id": <optional, echoed>}`. Parsing goes in two
//! steps, the line to a JSON value and then the arguments of the named command, so each kind of
//! bad input gets its own stable [`ErrorCode`].

use serde::Deserialize;
use serde_json::Value;

/// Stable error codes; clients match on these strings, so never rename one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorCode {
    MalformedJson,
    BadRequest,
    UnknownCommand,
    BadArgument,
    OutOfRange,
    NotManual,
    UnknownAlarm,
    NotRaised,
    NotShelved,
    RequestTooLarge,
    Unauthorised,
    Forbidden,
    TooManyConnections,
    IdleTimeout,
    Refused,
    Timeout,
    Unavailable,
    Busy,
}

impl ErrorCode {
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::MalformedJson => "malformed-json",
            ErrorCode::BadRequest => "bad-request",
            ErrorCode::UnknownCommand => "unknown-command",
            ErrorCode::BadArgument => "bad-argument",
            ErrorCode::OutOfRange => "out-of-range",
            ErrorCode::NotManual => "not-manual",
            ErrorCode::UnknownAlarm => "unknown-alarm",
            ErrorCode::NotRaised => "not-raised",
            ErrorCode::NotShelved => "not-shelved",
            ErrorCode::RequestTooLarge => "request-too-large",
            ErrorCode::Unauthorised => "unauthorised",
            ErrorCode::Forbidden => "forbidden",
            ErrorCode::TooManyConnections => "too-many-connections",
            ErrorCode::IdleTimeout => "idle-timeout",
            ErrorCode::Refused => "refused",
            ErrorCode::Timeout => "timeout",
            ErrorCode::Unavailable => "unavailable",
            ErrorCode::Busy => "busy",
        }
    }
}

/// A request that cannot be carried out, with the reason for the operator.
#[derive(Debug, Clone, PartialEq)]
pub struct ProtoError {
    pub code: ErrorCode,
    pub message: String,
}

impl ProtoError {
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
}

use filmcd_core::control::ControllerKind;
use filmcd_core::zone::ZoneMode;

/// Zones as written by the operator (1-based, as on the line): `7`, `[3, 4, 9]` or `"3-9"`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum ZoneSpec {
    One(u64),
    List(Vec<u64>),
    Text(String),
}

/// An inclusive 0-based zone range as `shm::Command` carries it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ZoneRange {
    pub first: u32,
    pub last: u32,
}

/// Most items (numbers, or parts of a text list) one zone set may have: more than any line has
/// zones, so a real request never meets it, and a hostile one is refused before anything is
/// expanded.
pub const MAX_ZONE_ITEMS: usize = crate::shm::MAX_ZONES;

impl ZoneSpec {
    /// Checks every zone against `zones` and folds them into sorted, disjoint 0-based ranges.
    /// Work and memory are bounded by `zones` and [`MAX_ZONE_ITEMS`], whatever the request:
    /// items are counted and range ends checked before a range is expanded, and the zones are
    /// marked in a table of `zones` entries.
    pub fn ranges(&self, zones: usize) -> Result<Vec<ZoneRange>, ProtoError> {
        let spans: Vec<(u64, u64)> = match self {
            ZoneSpec::One(z) => vec![(*z, *z)],
            ZoneSpec::List(v) => {
                too_many(v.len())?;
                v.iter().map(|&z| (z, z)).collect()
            }
            ZoneSpec::Text(s) => parse_text(s)?,
        };
        if spans.is_empty() {
            return Err(ProtoError::new(
                ErrorCode::BadArgument,
                "zones: no zone given",
            ));
        }
        let outside = |z: u64| z == 0 || z > zones as u64;
        if let Some(bad) = spans
            .iter()
            .flat_map(|&(a, b)| [a, b])
            .find(|&z| outside(z))
        {
            return Err(ProtoError::new(
                ErrorCode::OutOfRange,
                format!("zones: zone {bad} is outside 1–{zones}"),
            ));
        }
        let mut marked = vec![false; zones];
        for (a, b) in spans {
            marked[(a - 1) as usize..b as usize].fill(true);
        }
        let mut out: Vec<ZoneRange> = Vec::new();
        for z0 in (0..zones).filter(|&z| marked[z]) {
            let z0 = z0 as u32;
            match out.last_mut() {
                Some(r) if r.last + 1 == z0 => r.last = z0,
                _ => out.push(ZoneRange {
                    first: z0,
                    last: z0,
                }),
            }
        }
        Ok(out)
    }
}

fn too_many(items: usize) -> Result<(), ProtoError> {
    if items > MAX_ZONE_ITEMS {
        return Err(ProtoError::new(
            ErrorCode::BadArgument,
            format!("zones: at most {MAX_ZONE_ITEMS} items in a zone set, got {items}"),
        ));
    }
    Ok(())
}

/// `"7"`, `"3-9"` or `"1,4-6"` as inclusive spans `(first, last)`, 1-based, not expanded.
pub fn parse_text(s: &str) -> Result<Vec<(u64, u64)>, ProtoError> {
    let bad = || {
        ProtoError::new(
            ErrorCode::BadArgument,
            format!("zones: expected like \"7\", \"3-9\" or \"1,4-6\", got {s:?}"),
        )
    };
    too_many(s.split(',').count())?;
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim) {
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let a: u64 = a.parse().map_err(|_| bad())?;
        let b: u64 = b.parse().map_err(|_| bad())?;
        if a > b {
            return Err(bad());
        }
        out.push((a, b));
    }
    Ok(out)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetZoneMode {
    pub zones: ZoneSpec,
    pub mode: ZoneMode,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetZoneSetpoint {
    pub zones: ZoneSpec,
    pub setpoint_pct: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetController {
    pub controller: ControllerKind,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AckAlarm {
    /// An alarm name, or `"all"`.
    pub alarm: String,
    /// 1-based; for a zoned alarm without it, every zone.
    #[serde(default)]
    pub zone: Option<u64>,
}

/// Longest shelve: ISA-18.2 wants shelving time-limited, so a forgotten one still ends.
pub const MAX_SHELVE_MINUTES: u64 = 24 * 60;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShelveAlarm {
    pub alarm: String,
    /// 1-based; for a zoned alarm without it, every zone.
    #[serde(default)]
    pub zone: Option<u64>,
    /// 1 to [`MAX_SHELVE_MINUTES`].
    pub minutes: u64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnshelveAlarm {
    pub alarm: String,
    #[serde(default)]
    pub zone: Option<u64>,
}

/// A time as a client writes it: RFC 3339 text, `now`, `-2h`…, or milliseconds since 1970.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum TimeSpec {
    UnixMs(u64),
    Text(String),
}

impl TimeSpec {
    /// UTC ns, `now_ns` anchoring relative times.
    pub fn resolve(&self, key: &str, now_ns: u64) -> Result<u64, ProtoError> {
        match self {
            TimeSpec::UnixMs(ms) => ms.checked_mul(1_000_000).ok_or_else(|| {
                ProtoError::new(
                    ErrorCode::OutOfRange,
                    format!("{key}: {ms} ms is too far out"),
                )
            }),
            TimeSpec::Text(t) => crate::historian::time::parse(t, now_ns)
                .map_err(|e| ProtoError::new(ErrorCode::BadArgument, format!("{key}: {e}"))),
        }
    }
}

/// `history`: one page of the historian's rows (docs/historian.md).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct History {
    pub from: TimeSpec,
    pub to: TimeSpec,
    /// profile, stats, setpoints, alarms or audit.
    pub what: String,
    /// 1-based.
    #[serde(default)]
    pub zone: Option<u64>,
    /// The `next` cursor of the previous page.
    #[serde(default)]
    pub after: Option<String>,
    #[serde(default)]
    pub limit: Option<u64>,
}

/// `recipe`, `load-recipe`: a recipe by name.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecipeName {
    pub name: String,
}

/// A parsed request.
#[derive(Debug)]
pub enum Request {
    Status,
    Stats,
    Zones,
    SetZoneMode(SetZoneMode),
    SetZoneSetpoint(SetZoneSetpoint),
    SetController(SetController),
    Hold,
    Resume,
    Alarms,
    AckAlarm(AckAlarm),
    ShelveAlarm(ShelveAlarm),
    UnshelveAlarm(UnshelveAlarm),
    Profile,
    /// The fault monitor's recent residuals.
    Fdd,
    Subscribe,
    History(History),
    Recipes,
    Recipe(RecipeName),
    /// Engineers only.
    LoadRecipe(RecipeName),
}

impl Request {
    /// True for the requests that change the line (operators only).
    pub fn is_change(&self) -> bool {
        matches!(
            self,
            Request::SetZoneMode(_)
                | Request::SetZoneSetpoint(_)
                | Request::SetController(_)
                | Request::Hold
                | Request::Resume
                | Request::AckAlarm(_)
                | Request::ShelveAlarm(_)
                | Request::UnshelveAlarm(_)
                | Request::LoadRecipe(_)
        )
    }

    /// True for the engineering changes (engineers only): a recipe changes the grade's limits,
    /// target and controller.
    pub fn is_engineering(&self) -> bool {
        matches!(self, Request::LoadRecipe(_))
    }
}

/// Parses one request line; returns the echoed `id` (if readable) alongside.
pub fn parse(line: &[u8]) -> (Option<Value>, Result<Request, ProtoError>) {
    let value: Value = match serde_json::from_slice(line) {
        Ok(v) => v,
        Err(e) => {
            return (
                None,
                Err(ProtoError::new(
                    ErrorCode::MalformedJson,
                    format!("not valid JSON: {e}"),
                )),
            );
        }
    };
    let Value::Object(mut map) = value else {
        return (
            None,
            Err(ProtoError::new(
                ErrorCode::BadRequest,
                "a request must be a JSON object",
            )),
        );
    };
    let id = map.remove("id");
    let cmd = match map.remove("cmd") {
        Some(Value::String(s)) => s,
        Some(_) => {
            return (
                id,
                Err(ProtoError::new(
                    ErrorCode::BadRequest,
                    "\"cmd\" must be a string",
                )),
            );
        }
        None => {
            return (
                id,
                Err(ProtoError::new(ErrorCode::BadRequest, "missing \"cmd\"")),
            );
        }
    };
    let args = Value::Object(map);
    (id, request(&cmd, args))
}

fn request(cmd: &str, args: Value) -> Result<Request, ProtoError> {
    fn no_args(cmd: &str, args: &Value, r: Request) -> Result<Request, ProtoError> {
        match args.as_object() {
            Some(m) if m.is_empty() => Ok(r),
            _ => Err(ProtoError::new(
                ErrorCode::BadArgument,
                format!("{cmd} takes no arguments"),
            )),
        }
    }
    fn typed<T: serde::de::DeserializeOwned>(cmd: &str, args: Value) -> Result<T, ProtoError> {
        serde_json::from_value(args)
            .map_err(|e| ProtoError::new(ErrorCode::BadArgument, format!("{cmd}: {e}")))
    }
    match cmd {
        "status" => no_args(cmd, &args, Request::Status),
        "stats" => no_args(cmd, &args, Request::Stats),
        "zones" => no_args(cmd, &args, Request::Zones),
        "hold" => no_args(cmd, &args, Request::Hold),
        "resume" => no_args(cmd, &args, Request::Resume),
        "alarms" => no_args(cmd, &args, Request::Alarms),
        "profile" => no_args(cmd, &args, Request::Profile),
        "fdd" => no_args(cmd, &args, Request::Fdd),
        "subscribe" => no_args(cmd, &args, Request::Subscribe),
        "set-zone-mode" => typed(cmd, args).map(Request::SetZoneMode),
        "set-zone-setpoint" => typed(cmd, args).map(Request::SetZoneSetpoint),
        "set-controller" => typed(cmd, args).map(Request::SetController),
        "ack-alarm" => typed(cmd, args).map(Request::AckAlarm),
        "shelve-alarm" => typed(cmd, args).map(Request::ShelveAlarm),
        "unshelve-alarm" => typed(cmd, args).map(Request::UnshelveAlarm),
        "history" => typed(cmd, args).map(Request::History),
        "recipes" => no_args(cmd, &args, Request::Recipes),
        "recipe" => typed(cmd, args).map(Request::Recipe),
        "load-recipe" => typed(cmd, args).map(Request::LoadRecipe),
        other => Err(ProtoError::new(
            ErrorCode::UnknownCommand,
            format!("unknown command {other:?}"),
        )),
    }
}

/// The success line: `{"ok": true, "id": ..., "result": ...}`.
pub fn ok_line(id: Option<Value>, result: Value) -> String {
    let mut v = serde_json::json!({ "ok": true, "result": result });
    if let Some(id) = id {
        v["id"] = id;
    }
    let mut s = v.to_string();
    s.push('\n');
    s
}

/// The error line: `{"ok": false, "id": ..., "error": {"code": ..., "message": ...}}`.
pub fn error_line(id: Option<Value>, e: &ProtoError) -> String {
    let mut v = serde_json::json!({ "ok": false, "error": { "code": e.code.as_str(), "message": e.message } });
    if let Some(id) = id {
        v["id"] = id;
    }
    let mut s = v.to_string();
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recipe_requests_parse_and_loading_one_is_an_engineers_change() {
        let (_, r) = parse(br#"{"cmd":"load-recipe","name":"edges-thin"}"#);
        let r = r.unwrap();
        assert!(matches!(&r, Request::LoadRecipe(n) if n.name == "edges-thin"));
        assert!(r.is_change() && r.is_engineering());
        let (_, r) = parse(br#"{"cmd":"recipes"}"#);
        assert!(!r.unwrap().is_change());
        let (_, r) = parse(br#"{"cmd":"recipe","name":"flat","x":1}"#);
        assert_eq!(r.unwrap_err().code, ErrorCode::BadArgument);
        let (_, r) = parse(br#"{"cmd":"set-controller","controller":"imc"}"#);
        assert!(!r.unwrap().is_engineering());
    }

    #[test]
    fn zone_lists_fold_into_zero_based_ranges() {
        let r = ZoneSpec::List(vec![9, 3, 4, 5, 4]).ranges(49).unwrap();
        assert_eq!(
            r,
            [
                ZoneRange { first: 2, last: 4 },
                ZoneRange { first: 8, last: 8 }
            ]
        );
        let r = ZoneSpec::Text("3-9".into()).ranges(49).unwrap();
        assert_eq!(r, [ZoneRange { first: 2, last: 8 }]);
    }

    #[test]
    fn zone_zero_and_beyond_count_refused() {
        assert_eq!(
            ZoneSpec::One(0).ranges(49).unwrap_err().code,
            ErrorCode::OutOfRange
        );
        assert_eq!(
            ZoneSpec::One(50).ranges(49).unwrap_err().code,
            ErrorCode::OutOfRange
        );
        assert_eq!(
            ZoneSpec::Text("9-3".into()).ranges(49).unwrap_err().code,
            ErrorCode::BadArgument
        );
    }

    #[test]
    fn hostile_zone_sets_are_refused_before_expansion() {
        // 10,000 full-width ranges would expand to millions of zones; refused by count.
        let many = vec!["1-49"; 10_000].join(",");
        let e = ZoneSpec::Text(many).ranges(49).unwrap_err();
        assert_eq!(e.code, ErrorCode::BadArgument);
        assert!(e.message.contains("at most"), "{}", e.message);
        let e = ZoneSpec::List(vec![1; MAX_ZONE_ITEMS + 1])
            .ranges(49)
            .unwrap_err();
        assert_eq!(e.code, ErrorCode::BadArgument);
        // A range reaching past the line is refused by its end, not expanded.
        let e = ZoneSpec::Text(format!("1-{}", u64::MAX))
            .ranges(49)
            .unwrap_err();
        assert_eq!(e.code, ErrorCode::OutOfRange);
        // Overlapping spans up to the item limit fold to one range.
        let r = ZoneSpec::Text(vec!["1-49"; MAX_ZONE_ITEMS].join(","))
            .ranges(49)
            .unwrap();
        assert_eq!(r, [ZoneRange { first: 0, last: 48 }]);
    }
}
