//! A HIL bench with the web HMI on: users made by `filmcd hmi-user`, the plant and the runtime
//! as processes, and a small HTTP client that keeps the session cookie and the CSRF token.

#![allow(dead_code)] // each test binary uses part of it

use std::io::Write;
use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::{Value, json};

use crate::common::*;

pub const OPERATOR: (&str, &str) = ("ana", "operator-pass-1");
pub const VIEWER: (&str, &str) = ("vic", "viewer-pass-1");

/// Adds a user through the CLI, as an engineer would.
pub fn add_user(file: &std::path::Path, name: &str, role: &str, password: &str) {
    let mut c = Command::new(filmcd_bin())
        .args(["hmi-user", "--users-file"])
        .arg(file)
        .args(["--name", name, "--role", role])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    writeln!(c.stdin.take().unwrap(), "{password}").unwrap();
    assert!(c.wait().unwrap().success(), "filmcd hmi-user failed");
}

/// Enables the HMI in the bench's runtime config on a free port; returns its base URL.
pub fn enable_hmi(hil: &mut Hil) -> String {
    let users = hil.path("hmi-users.toml");
    add_user(&users, OPERATOR.0, "operator", OPERATOR.1);
    add_user(&users, VIEWER.0, "viewer", VIEWER.1);
    let port = free_tcp();
    set(&mut hil.rt, "hmi.enabled", true);
    set(&mut hil.rt, "hmi.listen", format!("127.0.0.1:{port}"));
    set(&mut hil.rt, "hmi.users_file", users.display().to_string());
    hil.write();
    format!("http://127.0.0.1:{port}")
}

/// Waits until the HMI answers and the socket has seen the writer.
pub fn wait_ready(hil: &Hil, base: &str) {
    let h = Http::new(base);
    wait_for(Duration::from_secs(30), || {
        (h.get("/api/me").0 == 401).then_some(())
    })
    .unwrap_or_else(|| panic!("hmi never answered: {}", hil.read("runtime.err")));
    let mut op = Http::new(base);
    op.login(OPERATOR.0, OPERATOR.1);
    wait_for(Duration::from_secs(30), || {
        let (_, v) = op.get_json("/api/frame");
        v["zones"]["zones"].is_array().then_some(())
    })
    .unwrap_or_else(|| panic!("no zones in the frame: {}", hil.read("runtime.err")));
}

pub struct Http {
    agent: ureq::Agent,
    pub base: String,
    pub cookie: Option<String>,
    pub csrf: Option<String>,
}

impl Http {
    pub fn new(base: &str) -> Self {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(Duration::from_secs(10)))
            .build()
            .into();
        Self {
            agent,
            base: base.into(),
            cookie: None,
            csrf: None,
        }
    }

    pub fn get(&self, path: &str) -> (u16, String) {
        let mut r = self.agent.get(format!("{}{path}", self.base));
        if let Some(c) = &self.cookie {
            r = r.header("Cookie", c);
        }
        // 0: no answer (not listening yet, or the connection was refused).
        let Ok(mut resp) = r.call() else {
            return (0, String::new());
        };
        let status = resp.status().as_u16();
        (status, resp.body_mut().read_to_string().unwrap_or_default())
    }

    pub fn get_json(&self, path: &str) -> (u16, Value) {
        let (s, b) = self.get(path);
        (s, serde_json::from_str(&b).unwrap_or(Value::Null))
    }

    /// POSTs JSON with the session cookie, the CSRF token (unless `csrf` is false) and any
    /// extra headers; also returns the cookie the answer sets.
    fn post_raw(
        &self,
        path: &str,
        body: &Value,
        csrf: bool,
        extra: &[(&str, &str)],
    ) -> (u16, Value, Option<String>) {
        let mut r = self
            .agent
            .post(format!("{}{path}", self.base))
            .header("Content-Type", "application/json");
        if let Some(c) = &self.cookie {
            r = r.header("Cookie", c);
        }
        if csrf && let Some(t) = &self.csrf {
            r = r.header("X-CSRF-Token", t);
        }
        for (k, v) in extra {
            r = r.header(*k, *v);
        }
        let Ok(mut resp) = r.send(body.to_string()) else {
            return (0, Value::Null, None);
        };
        let status = resp.status().as_u16();
        let cookie = resp
            .headers()
            .get("set-cookie")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.split(';').next())
            .map(str::to_string);
        let text = resp.body_mut().read_to_string().unwrap_or_default();
        (
            status,
            serde_json::from_str(&text).unwrap_or(Value::Null),
            cookie,
        )
    }

    pub fn post(
        &self,
        path: &str,
        body: &Value,
        csrf: bool,
        extra: &[(&str, &str)],
    ) -> (u16, Value) {
        let (s, v, _) = self.post_raw(path, body, csrf, extra);
        (s, v)
    }

    pub fn login(&mut self, user: &str, password: &str) -> (u16, Value) {
        let (s, v, cookie) = self.post_raw(
            "/api/login",
            &json!({"user": user, "password": password}),
            false,
            &[],
        );
        if s == 200 {
            self.csrf = v["csrf"].as_str().map(str::to_string);
            self.cookie = cookie;
        }
        (s, v)
    }

    pub fn command(&self, body: Value) -> (u16, Value) {
        self.post("/api/command", &body, true, &[])
    }
}
