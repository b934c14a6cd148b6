//! The HMI's routes: the embedded page and its assets, login, the live frame stream (SSE), the
//! kept history, operator commands, and `/metrics`.
//!
//! Every route but the page, its assets, login and `/metrics` needs a session; a command also
//! needs the session's CSRF token in `X-CSRF-Token` and a same-origin request, and then goes to
//! the control socket through the gateway — the socket's checks, error codes and audit decide.

use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{ConnectInfo, Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use serde::Deserialize;
use serde_json::{Value, json};

use super::assets;
use super::feed::Feed;
use super::metrics;
use super::session::{self, Session, Sessions};
use super::users::Users;
use crate::control_socket::Gateway;
use crate::control_socket::protocol::{self, ErrorCode, History, ProtoError, Request, TimeSpec};
use crate::identity::{self, Accounting, AuditRecord, Identity, Role, UserPeer};

#[derive(Clone)]
pub struct App {
    pub feed: Arc<Feed>,
    pub gateway: Gateway,
    pub sessions: Sessions,
    pub users: Arc<Users>,
    pub streams: Accounting,
    pub tls: bool,
}

pub fn router(app: App) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/assets/{name}", get(asset))
        .route("/api/login", post(login))
        .route("/api/logout", post(logout))
        .route("/api/me", get(me))
        .route("/api/frame", get(frame))
        .route("/api/history", get(history))
        .route("/api/trend", get(trend))
        .route("/api/events", get(events))
        .route("/api/command", post(command))
        .route("/metrics", get(metrics_route))
        .with_state(app)
}

/// The error body every refusal has: the control socket's shape and codes.
fn refusal(status: StatusCode, code: ErrorCode, message: impl Into<String>) -> Response {
    let body = json!({"ok": false, "error": {"code": code.as_str(), "message": message.into()}});
    (status, no_store(), axum::Json(body)).into_response()
}

fn no_store() -> [(header::HeaderName, &'static str); 1] {
    [(header::CACHE_CONTROL, "no-store")]
}

fn status_of(code: ErrorCode) -> StatusCode {
    match code {
        ErrorCode::Unauthorised => StatusCode::UNAUTHORIZED,
        ErrorCode::Forbidden => StatusCode::FORBIDDEN,
        ErrorCode::Busy | ErrorCode::Unavailable | ErrorCode::Timeout => {
            StatusCode::SERVICE_UNAVAILABLE
        }
        ErrorCode::Refused | ErrorCode::NotManual => StatusCode::CONFLICT,
        ErrorCode::RequestTooLarge => StatusCode::PAYLOAD_TOO_LARGE,
        _ => StatusCode::BAD_REQUEST,
    }
}

fn proto_refusal(e: &ProtoError) -> Response {
    refusal(status_of(e.code), e.code, e.message.clone())
}

fn login_needed() -> Response {
    refusal(
        StatusCode::UNAUTHORIZED,
        ErrorCode::Unauthorised,
        "log in first",
    )
}

/// The session a request's cookie names.
fn session_of(app: &App, h: &HeaderMap) -> Option<(String, Session)> {
    let cookies = h.get(header::COOKIE)?.to_str().ok()?;
    let token = session::token_in_cookies(cookies)?;
    app.sessions.get(token).map(|s| (token.to_string(), s))
}

/// A change must come from our own page: browsers send `Sec-Fetch-Site` and `Origin` on
/// cross-site requests, and a same-site page cannot set a cross-origin `X-CSRF-Token` header.
fn same_origin(h: &HeaderMap) -> bool {
    if let Some(site) = h.get("sec-fetch-site").and_then(|v| v.to_str().ok())
        && site != "same-origin"
        && site != "none"
    {
        return false;
    }
    match (
        h.get(header::ORIGIN).and_then(|v| v.to_str().ok()),
        h.get(header::HOST).and_then(|v| v.to_str().ok()),
    ) {
        (None, _) => true,
        (Some(o), Some(host)) => {
            o.strip_prefix("http://")
                .or_else(|| o.strip_prefix("https://"))
                == Some(host)
        }
        (Some(_), None) => false,
    }
}

fn csrf_ok(h: &HeaderMap, s: &Session) -> bool {
    h.get("x-csrf-token")
        .and_then(|v| v.to_str().ok())
        .is_some_and(|t| session::same_secret(t, &s.csrf))
}

fn user_identity(s: &Session, remote: SocketAddr) -> Identity {
    Identity::User(UserPeer {
        name: s.user.clone(),
        front_end: "hmi",
        remote: Some(remote),
    })
}

async fn index() -> Response {
    assets::page()
}

async fn asset(Path(name): Path<String>) -> Response {
    assets::file(&name)
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct LoginBody {
    user: String,
    password: String,
}

async fn login(
    State(app): State<App>,
    ConnectInfo(remote): ConnectInfo<SocketAddr>,
    h: HeaderMap,
    body: Bytes,
) -> Response {
    if !same_origin(&h) {
        return refusal(
            StatusCode::FORBIDDEN,
            ErrorCode::Forbidden,
            "cross-site request refused",
        );
    }
    let Ok(b) = serde_json::from_slice::<LoginBody>(&body) else {
        return refusal(
            StatusCode::BAD_REQUEST,
            ErrorCode::BadRequest,
            "expected {\"user\": …, \"password\": …}",
        );
    };
    let users = app.users.clone();
    let name = b.user.clone();
    // argon2id is slow on purpose: off the async threads.
    let found = tokio::task::spawn_blocking(move || {
        users
            .verify(&b.user, &b.password)
            .map(|u| (u.name.clone(), u.role))
    })
    .await
    .ok()
    .flatten();
    let Some((user, role)) = found else {
        let who = Identity::User(UserPeer {
            name,
            front_end: "hmi",
            remote: Some(remote),
        });
        identity::refused_connection(&who, "unknown user or wrong password");
        // Slows a password-guessing script down without holding any shared resource.
        tokio::time::sleep(Duration::from_millis(300)).await;
        return refusal(
            StatusCode::UNAUTHORIZED,
            ErrorCode::Unauthorised,
            "unknown user or wrong password",
        );
    };
    let (token, s) = app.sessions.open(&user, role);
    AuditRecord {
        who: &user_identity(&s, remote),
        role,
        change: "login",
        what: "hmi",
        old: "",
        new: "",
        outcome: "applied",
    }
    .log();
    let secure = if app.tls { "; Secure" } else { "" };
    let cookie = format!(
        "{}={token}; Path=/; HttpOnly; SameSite=Strict{secure}",
        session::COOKIE
    );
    let mut r = axum::Json(json!({"ok": true, "user": user, "role": role.name(), "csrf": s.csrf}))
        .into_response();
    if let Ok(v) = HeaderValue::from_str(&cookie) {
        r.headers_mut().insert(header::SET_COOKIE, v);
    }
    r.headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    r
}

async fn logout(State(app): State<App>, h: HeaderMap) -> Response {
    if let Some((token, s)) = session_of(&app, &h)
        && csrf_ok(&h, &s)
    {
        app.sessions.close(&token);
    }
    let cookie = format!(
        "{}=; Path=/; Max-Age=0; HttpOnly; SameSite=Strict",
        session::COOKIE
    );
    let mut r = axum::Json(json!({"ok": true})).into_response();
    if let Ok(v) = HeaderValue::from_str(&cookie) {
        r.headers_mut().insert(header::SET_COOKIE, v);
    }
    r
}

async fn me(State(app): State<App>, h: HeaderMap) -> Response {
    match session_of(&app, &h) {
        Some((_, s)) => (
            no_store(),
            axum::Json(json!({"ok": true, "user": s.user, "role": s.role.name(), "csrf": s.csrf})),
        )
            .into_response(),
        None => login_needed(),
    }
}

fn json_text(text: String) -> Response {
    (
        [
            (header::CONTENT_TYPE, "application/json"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        text,
    )
        .into_response()
}

async fn frame(State(app): State<App>, h: HeaderMap) -> Response {
    if session_of(&app, &h).is_none() {
        return login_needed();
    }
    json_text(app.feed.latest().json.clone())
}

async fn history(State(app): State<App>, h: HeaderMap) -> Response {
    if session_of(&app, &h).is_none() {
        return login_needed();
    }
    json_text(app.feed.history().to_string())
}

async fn events(State(app): State<App>, h: HeaderMap) -> Response {
    let Some((_, s)) = session_of(&app, &h) else {
        return login_needed();
    };
    // Per-role stream slots: viewers' pages can never take the ones kept for operators.
    let slot = match app.streams.admit(s.role) {
        Ok(slot) => slot,
        Err(full) => {
            return refusal(
                StatusCode::SERVICE_UNAVAILABLE,
                ErrorCode::TooManyConnections,
                full.to_string(),
            );
        }
    };
    // The slot travels with the stream and is freed when the browser goes.
    let st = (app.feed.reader(), slot);
    let stream = futures_util::stream::unfold(st, |(mut reader, slot)| async move {
        let fr = reader.next().await?;
        let ev = Event::default()
            .event("frame")
            .id(fr.seq.to_string())
            .data(fr.json.as_str());
        Some((Ok::<Event, Infallible>(ev), (reader, slot)))
    });
    Sse::new(stream)
        .keep_alive(KeepAlive::default())
        .into_response()
}

async fn command(
    State(app): State<App>,
    ConnectInfo(remote): ConnectInfo<SocketAddr>,
    h: HeaderMap,
    body: Bytes,
) -> Response {
    let Some((_, s)) = session_of(&app, &h) else {
        return login_needed();
    };
    if !same_origin(&h) || !csrf_ok(&h, &s) {
        return refusal(
            StatusCode::FORBIDDEN,
            ErrorCode::Forbidden,
            "missing or wrong CSRF token, or a cross-site request; reload the page",
        );
    }
    let (_, parsed) = protocol::parse(&body);
    let req = match parsed {
        Ok(r) if r.is_change() => r,
        Ok(_) => {
            return refusal(
                StatusCode::BAD_REQUEST,
                ErrorCode::BadRequest,
                "only changes are posted here; the screens read the live stream",
            );
        }
        Err(e) => return proto_refusal(&e),
    };
    match app
        .gateway
        .request(user_identity(&s, remote), s.role, req)
        .await
    {
        Ok(v) => (no_store(), axum::Json(json!({"ok": true, "result": v}))).into_response(),
        Err(e) => proto_refusal(&e),
    }
}

// `GET /api/trend?from=-8h`: the trend screen's longer windows, read from the historian with the
// same `history` query (`stats`) as `filmcdctl history` — through the control socket's gateway,
// so its paging, its bounded query slots and its errors apply — a page at a time up to
// `TREND_MAX_ROWS` rows. Without `[historian]` the socket answers `unavailable` and the page
// keeps its in-memory trend.
/// Most traverses one trend answer carries (24 h at one traverse per 20 s is 4 320).
pub const TREND_MAX_ROWS: usize = 5_000;
/// Longest `from` text taken.
const MAX_FROM_LEN: usize = 40;

#[derive(Debug, Deserialize)]
pub struct TrendQuery {
    /// RFC 3339 text, `-8h` …, or ms since 1970 as text (the `history` request's forms).
    from: String,
}

pub async fn trend(
    State(app): State<App>,
    ConnectInfo(remote): ConnectInfo<SocketAddr>,
    h: HeaderMap,
    Query(q): Query<TrendQuery>,
) -> Response {
    let Some((_, s)) = session_of(&app, &h) else {
        return login_needed();
    };
    if q.from.len() > MAX_FROM_LEN {
        return proto_refusal(&ProtoError::new(
            ErrorCode::BadArgument,
            format!("from: at most {MAX_FROM_LEN} characters"),
        ));
    }
    let from = match q.from.parse::<u64>() {
        Ok(ms) => TimeSpec::UnixMs(ms),
        Err(_) => TimeSpec::Text(q.from.clone()),
    };
    let mut columns: Value;
    let (mut rows, mut after) = (Vec::new(), None::<String>);
    let truncated = loop {
        let req = Request::History(History {
            from: from.clone(),
            to: TimeSpec::Text("now".into()),
            what: "stats".into(),
            zone: None,
            after: after.take(),
            limit: None,
        });
        let page = match app
            .gateway
            .request(user_identity(&s, remote), s.role, req)
            .await
        {
            Ok(p) => p,
            Err(e) => return proto_refusal(&e),
        };
        columns = page["columns"].clone();
        if let Some(r) = page["rows"].as_array() {
            rows.extend(r.iter().cloned());
        }
        match page["next"].as_str() {
            Some(_) if rows.len() >= TREND_MAX_ROWS => break true,
            Some(next) => after = Some(next.to_string()),
            None => break false,
        }
    };
    rows.truncate(TREND_MAX_ROWS);
    json_text(
        json!({"source": "historian", "columns": columns, "rows": rows, "truncated": truncated})
            .to_string(),
    )
}

async fn metrics_route(State(app): State<App>, h: HeaderMap) -> Response {
    let accept = h
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let (snap, alarms) = match app.gateway.snapshot().await {
        Ok(x) => x,
        Err(e) => return proto_refusal(&e),
    };
    let counters = metrics::HmiCounters {
        streams: app.streams.open(Role::Viewer)
            + app.streams.open(Role::Operator)
            + app.streams.open(Role::Engineer),
        dropped_frames: &app.feed.dropped,
    };
    let now_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64);
    let reg = metrics::registry(&snap, &alarms, &counters, now_ms);
    let (ctype, body) = metrics::encode(&reg, accept);
    ([(header::CONTENT_TYPE, ctype)], body).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn a_cross_site_post_is_not_same_origin() {
        assert!(same_origin(&headers(&[("host", "127.0.0.1:8080")])));
        assert!(same_origin(&headers(&[
            ("host", "127.0.0.1:8080"),
            ("origin", "http://127.0.0.1:8080"),
            ("sec-fetch-site", "same-origin"),
        ])));
        assert!(!same_origin(&headers(&[
            ("host", "127.0.0.1:8080"),
            ("origin", "http://evil.example"),
        ])));
        assert!(!same_origin(&headers(&[
            ("host", "127.0.0.1:8080"),
            ("sec-fetch-site", "cross-site"),
        ])));
    }
}
