#!/usr/bin/env bash
# Runs every test of the workspace: the unit, integration and HIL tests (plant and runtime as
# separate processes on loopback). Sets up what the tests use first: the python-can venv for
# the cannelloni interop test. Idempotent; safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x tests/interop/.venv/bin/python ]; then
    bash tests/interop/setup_venv.sh || echo "python-can venv could not be set up: its interop test will say SKIPPED"
fi
# The HMI's browser test drives Debian's chromium through chromedriver, and its metrics test
# checks with promtool (package prometheus); curl and openssl serve the HTTPS test; the
# Sparkplug test starts its own mosquitto (an MQTT broker, installed in /usr/sbin); the
# historian's server test starts its own PostgreSQL (Debian keeps its binaries off PATH, in
# /usr/lib/postgresql/<version>/bin; the package's own cluster is not used). Installed here when
# missing and we may (root with apt-get); otherwise those tests say SKIPPED.
need=""
for p in chromium:chromium chromedriver:chromium-driver promtool:prometheus curl:curl openssl:openssl; do
    command -v "${p%%:*}" >/dev/null || need="$need ${p#*:}"
done
[ -x /usr/sbin/mosquitto ] || command -v mosquitto >/dev/null || need="$need mosquitto"
compgen -G '/usr/lib/postgresql/*/bin/postgres' >/dev/null || need="$need postgresql"
if [ -n "$need" ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $need \
        || echo "could not install$need: the tests that use them will say SKIPPED"
fi
# The test build builds every binary the HIL tests start (filmcd, filmcd-plant, filmcdctl) with
# the test build's features; a separate `cargo build` would compile the dependencies twice.
# cargo-nextest runs tests of different binaries side by side (.config/nextest.toml); without
# it, cargo's own runner takes one test binary at a time.
if cargo nextest --version >/dev/null 2>&1; then
    cargo nextest run --workspace --locked
    cargo test --workspace --locked --doc
    # nextest keeps a passing test's output to itself: show every SKIPPED line from its report.
    report=target/nextest/default/junit.xml
    if [ -f "$report" ]; then
        skipped=$(grep -o '[^>;]*SKIPPED[^&<]*' "$report" | sort -u || true)
        if [ -n "$skipped" ]; then printf 'Tests that skipped a part:\n%s\n' "$skipped"; fi
    fi
else
    cargo test --workspace --locked
fi
# The systemd units (systemd-analyze verify; exit 77 = the tool is not installed here).
rc=0; sh systemd/verify.sh || rc=$?
if [ "$rc" = 77 ]; then echo "systemd unit check SKIPPED: systemd-analyze not installed"; elif [ "$rc" != 0 ]; then exit "$rc"; fi
