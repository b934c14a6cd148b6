//! The web HMI in a real browser: Debian's chromium driven through chromedriver (WebDriver,
//! `fantoccini`), against the plant and the runtime running as processes. The page loads with
//! no script errors, the profile has a point per lane, an operator puts zone 7 in manual at
//! 48.5 % from the page, a viewer is refused, a silent heater node's alarm shows and is
//! acknowledged, and every screen is captured as a PNG.

mod common;
mod hmi_common;

use std::path::{Path, PathBuf};
use std::process::{Command as Proc, Stdio};
use std::time::{Duration, Instant};

use common::*;
use fantoccini::{Client, ClientBuilder, Locator};
use hmi_common::*;
use serde_json::{Value, json};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

fn ctl(hil: &Hil, args: &[&str]) -> Value {
    let out = Proc::new(env!("CARGO_BIN_EXE_filmcdctl"))
        .arg("--socket")
        .arg(hil.path("control.sock"))
        .arg("--json")
        .args(args)
        .output()
        .unwrap();
    serde_json::from_slice(&out.stdout).unwrap_or(Value::Null)
}

/// Where the screenshots go: `FILMCD_HMI_SCREENSHOTS`, else the target's test folder.
fn shots_dir() -> PathBuf {
    let d = std::env::var_os("FILMCD_HMI_SCREENSHOTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("hmi-screenshots"));
    std::fs::create_dir_all(&d).unwrap();
    d
}

struct Driver(std::process::Child);

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

async fn browser(port: u16, profile: &Path) -> Client {
    let caps: serde_json::Map<String, Value> = serde_json::from_value(json!({
        "browserName": "chrome",
        "goog:chromeOptions": {
            "binary": CHROMIUM,
            "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--window-size=1400,1000",
                format!("--user-data-dir={}", profile.display()),
            ],
        },
    }))
    .unwrap();
    let url = format!("http://127.0.0.1:{port}");
    let t = Instant::now();
    loop {
        let conn = hyper_util::client::legacy::connect::HttpConnector::new();
        match ClientBuilder::new(conn)
            .capabilities(caps.clone())
            .connect(&url)
            .await
        {
            Ok(c) => return c,
            Err(e) if t.elapsed() < Duration::from_secs(20) => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            Err(e) => panic!("chromedriver session: {e}"),
        }
    }
}

async fn js(c: &Client, script: &str) -> Value {
    c.execute(script, vec![]).await.unwrap()
}

async fn wait_js(c: &Client, script: &str, what: &str) -> Value {
    let t = Instant::now();
    loop {
        let v = js(c, script).await;
        if !(v.is_null() || v == json!(false)) {
            return v;
        }
        assert!(
            t.elapsed() < Duration::from_secs(40),
            "timed out waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// Clicks the element `css` selects. The page re-renders parts of itself from the live stream,
/// so an element found may be replaced before the click lands: find it again then.
async fn click(c: &Client, css: &str) {
    let mut tries = 0;
    loop {
        let found = c.find(Locator::Css(css)).await;
        match found {
            Ok(e) => match e.click().await {
                Ok(_) => return,
                Err(err) if tries < 20 && is_stale(&err) => {}
                Err(err) => panic!("clicking {css}: {err}"),
            },
            Err(err) if tries < 20 && is_stale(&err) => {}
            Err(err) => panic!("finding {css}: {err}"),
        }
        tries += 1;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn is_stale(e: &fantoccini::error::CmdError) -> bool {
    e.is_stale_element_reference()
}

async fn login(c: &Client, base: &str, user: &str, password: &str) {
    c.goto(base).await.unwrap();
    c.wait()
        .for_element(Locator::Css("#login-user"))
        .await
        .unwrap();
    wait_js(
        c,
        "return document.getElementById('login').open",
        "the login dialog",
    )
    .await;
    c.find(Locator::Css("#login-user"))
        .await
        .unwrap()
        .send_keys(user)
        .await
        .unwrap();
    c.find(Locator::Css("#login-password"))
        .await
        .unwrap()
        .send_keys(password)
        .await
        .unwrap();
    click(c, "#login-submit").await;
    wait_js(c, "return window.filmcd.role()", "the login").await;
}

async fn screenshot(c: &Client, name: &str) {
    let png = c.screenshot().await.unwrap();
    assert!(png.starts_with(b"\x89PNG"), "{name}: not a PNG");
    std::fs::write(shots_dir().join(format!("{name}.png")), png).unwrap();
}

async fn screen(c: &Client, name: &str) {
    click(c, &format!("#tabs button[data-screen={name}]")).await;
    tokio::time::sleep(Duration::from_millis(400)).await;
}

/// Clicks the bar of `zone` on the actuator chart, as a mouse click at its position.
async fn click_zone(c: &Client, zone: u32) {
    let script = format!(
        "const c = document.getElementById('actuator-canvas'); const r = c.getBoundingClientRect();
         const n = window.filmcd.zones(); const w = (c.width - 60) / n;
         const x = r.left + (50 + ({zone} - 0.5) * w) * r.width / c.width;
         const y = r.top + r.height / 2;
         c.dispatchEvent(new MouseEvent('click', {{clientX: x, clientY: y, bubbles: true}}));
         return window.filmcd.selected();"
    );
    let got = js(c, &script).await;
    assert_eq!(got, json!([zone]), "selected after clicking zone {zone}");
}

async fn confirm_and_wait(c: &Client, button: &str) -> String {
    js(
        c,
        "document.getElementById('result').textContent = ''; return 1",
    )
    .await;
    click(c, button).await;
    wait_js(
        c,
        "return document.getElementById('confirm').open",
        "the confirm dialog",
    )
    .await;
    click(c, "#confirm-yes").await;
    wait_js(
        c,
        "const t = document.getElementById('result').textContent; return t.length ? t : null",
        "the command's result",
    )
    .await
    .as_str()
    .unwrap_or_default()
    .to_string()
}

async fn errors(c: &Client) -> Value {
    js(c, "return window.__errors").await
}

#[test]
fn hmi_screens_work_in_a_real_browser() {
    if !Path::new(CHROMIUM).exists() || !Path::new(CHROMEDRIVER).exists() {
        println!(
            "browser test SKIPPED: {CHROMIUM} or {CHROMEDRIVER} is missing (Debian packages chromium, chromium-driver)"
        );
        return;
    }
    let mut hil = Hil::new("hmibrowser", 10.0, 10.0);
    let base = enable_hmi(&mut hil);
    // Heater node 2 goes silent 20 process seconds in and stays silent.
    let scenario = hil.path("silent.toml");
    std::fs::write(
        &scenario,
        "name = \"silent\"\n[[event]]\nkind = \"silent-node\"\nstart_s = 20.0\nnode_id = 2\n",
    )
    .unwrap();
    let _plant = hil.start_plant(&["--scenario", scenario.to_str().unwrap()]);
    let _rt = hil.start_runtime(&["run"], "runtime");
    wait_ready(&hil, &base);
    let lanes = hil.rt["line"]["lanes"].as_integer().unwrap();

    let port = free_tcp();
    let _driver = Driver(
        Proc::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let c = browser(port, &hil.path("chrome-op")).await;
        login(&c, &base, OPERATOR.0, OPERATOR.1).await;
        wait_js(
            &c,
            &format!("return window.filmcd.profilePoints() === {lanes}"),
            "a profile point per lane",
        )
        .await;
        assert_eq!(js(&c, "return window.filmcd.profilePoints()").await, json!(lanes));
        wait_js(&c, "return window.filmcd.lastSeq() > 3", "live frames").await;
        screenshot(&c, "profile").await;

        screen(&c, "actuators").await;
        wait_js(&c, "return window.filmcd.zones() > 0", "the zones").await;
        click_zone(&c, 7).await;
        let sp = c.find(Locator::Css("#act-setpoint")).await.unwrap();
        sp.clear().await.unwrap();
        sp.send_keys("48.5").await.unwrap();
        let r = confirm_and_wait(&c, "#act-manual").await;
        assert!(r.starts_with("applied"), "manual: {r}");
        let r = confirm_and_wait(&c, "#act-set").await;
        assert!(r.starts_with("applied"), "setpoint: {r}");
        let z = ctl(&hil, &["zones"]);
        assert_eq!(z["zones"][6]["mode"], "manual", "{z}");
        assert_eq!(z["zones"][6]["manual_pct"], 48.5, "{z}");
        wait_js(&c, "return window.filmcd.zoneState(7) === 'manual'", "zone 7 drawn as manual").await;
        wait_js(
            &c,
            "return document.getElementById('legend').textContent.length > 0",
            "the legend",
        )
        .await;
        screenshot(&c, "actuators").await;

        // Enough traverses for the contour and the trends to show a history.
        wait_js(&c, "return window.filmcd.traverses() >= 12", "12 traverses").await;
        screen(&c, "contour").await;
        screenshot(&c, "contour").await;
        screen(&c, "trends").await;
        // The third 2σ series: the controller model's prediction, named as such, with points.
        let series = wait_js(
            &c,
            "const s = window.filmcd.trendSeries().find((x) => x.label.startsWith('predicted optimum (controller model)'));
             return s && s.points > 0 ? window.filmcd.trendSeries() : null",
            "the predicted optimum's points on the 2σ trend",
        )
        .await;
        let labels: Vec<&str> = series
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|s| s["label"].as_str())
            .collect();
        assert_eq!(labels.len(), 4, "{series}");
        assert!(labels[2].starts_with("predicted optimum (controller model)"), "{series}");
        screenshot(&c, "trends").await;

        screen(&c, "alarms").await;
        wait_js(
            &c,
            "return document.querySelector('#alarm-table tr[data-alarm=\"heater-node-silent\"] button.ack') !== null",
            "the heater-node-silent alarm with its acknowledge button",
        )
        .await;
        screenshot(&c, "alarms").await;
        let r = confirm_and_wait(
            &c,
            "#alarm-table tr[data-alarm=\"heater-node-silent\"] button.ack",
        )
        .await;
        assert!(r.starts_with("applied"), "ack: {r}");
        let alarms = ctl(&hil, &["alarms"]);
        let inst = alarms["alarms"]
            .as_array()
            .and_then(|a| a.iter().find(|x| x["alarm"] == "heater-node-silent"))
            .cloned()
            .unwrap_or(Value::Null);
        assert_eq!(inst["acknowledged"], true, "{alarms}");
        assert_eq!(errors(&c).await, json!([]), "script errors (operator)");
        c.close().await.unwrap();

        // A viewer sees the screens but is refused a change, with the socket's code.
        let v = browser(port, &hil.path("chrome-viewer")).await;
        login(&v, &base, VIEWER.0, VIEWER.1).await;
        screen(&v, "actuators").await;
        wait_js(&v, "return document.getElementById('act-controller').options.length > 0", "frames").await;
        wait_js(&v, "return window.filmcd.zones() > 0", "the zones").await;
        click_zone(&v, 8).await;
        let r = confirm_and_wait(&v, "#act-manual").await;
        assert!(r.contains("refused (forbidden)"), "viewer: {r}");
        assert_eq!(ctl(&hil, &["zones"])["zones"][7]["mode"], "auto");
        assert_eq!(errors(&v).await, json!([]), "script errors (viewer)");
        v.close().await.unwrap();
    });
    println!("screenshots in {}", shots_dir().display());
}
