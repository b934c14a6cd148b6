#!/usr/bin/env bash
# Soak and chaos run (tests/soak.rs): `bash tests/soak.sh [hours]` runs the plant and the
# runtime for that many hours of line time (default 2) at a high time scale under the mixed
# fault schedule, and prints the figures as JSON (also kept in target/soak-report.json).
# FILMCD_SOAK_SCALE overrides the time scale (default 60 up to 2 h, else the span in 14 min).
set -euo pipefail
cd "$(dirname "$0")/.."
hours="${1:-2}"
report="${FILMCD_SOAK_REPORT:-$PWD/target/soak-report.json}"
mkdir -p "$(dirname "$report")"
FILMCD_SOAK_HOURS="$hours" FILMCD_SOAK_REPORT="$report" \
    cargo test --workspace --locked --test soak -- --nocapture
echo "soak report: $report"
