#!/usr/bin/env bash
# Fault-free `filmcd demo --json` at a ladder of time scales up to the largest the demo accepts
# (its time-scale check: the controller's step against a quarter traverse, the gauge's samples
# against a cycle's batch), asserting `alarms: []` for each; one line per run with the figures
# (scale, closed-loop and optimal 2σ, alarms, controller_step, overruns, plant lag), and the
# JSON summaries kept in target/scale-sweep/.
#
#   bash tests/scale_sweep.sh [scale ...]      (default: 15 30 60 90 120 150 180; runs of 1800 s)
#
# FILMCD_SWEEP_DURATION sets the process seconds per run, FILMCD_SWEEP_REPEAT the runs per
# scale. A scale the demo refuses is reported as refused (not a failure: the check decides).
set -euo pipefail
cd "$(dirname "$0")/.."
scales=("$@")
[ ${#scales[@]} -gt 0 ] || scales=(15 30 60 90 120 150 180)
duration="${FILMCD_SWEEP_DURATION:-1800}"
repeat="${FILMCD_SWEEP_REPEAT:-1}"
out="$PWD/target/scale-sweep"
mkdir -p "$out"
cargo test --workspace --locked --test demo_time_scale --no-run -q >/dev/null  # builds filmcd as the test command does
bin="$PWD/target/debug/filmcd"
fail=0
for s in "${scales[@]}"; do
    for r in $(seq 1 "$repeat"); do
        json="$out/demo-$s-$r.json"
        err="$out/demo-$s-$r.err"
        if ! "$bin" demo --json --time-scale "$s" --duration "$duration" \
            --config-dir runtime-config >"$json" 2>"$err"; then
            if grep -q "the largest time scale that fits" "$err"; then
                echo "scale $s run $r: refused — $(grep -o 'the largest time scale that fits is [0-9.]*' "$err")"
                continue
            fi
            echo "scale $s run $r: demo failed (see $err)"; fail=1; continue
        fi
        line=$(python3 - "$s" "$json" <<'PY'
import json, sys
s = json.loads(open(sys.argv[2]).read().splitlines()[-1])
st = s.get("controller_step") or {}
g = st.get("gauge") or {}
alarms = [a["name"] for a in s["alarms"]]
print(f"scale {sys.argv[1]}: 2sigma {s['closed_loop_2sigma_pct']:.4f} % vs optimum "
      f"{s['optimal_2sigma_pct']:.4f} %, alarms {alarms}, step {st.get('worst_step_ms', 0):.2f} ms "
      f"(deadline {st.get('deadline_ms', 0):.1f} ms, fits up to {st.get('largest_scale') or 0:.0f}x), "
      f"gauge {g.get('samples_per_cycle', 0):.0f}/{g.get('batch_samples', 0)} samples a cycle, "
      f"overruns {s['overruns']}, plant late ticks {s['plant_timing']['late_ticks']} "
      f"(max lag {s['plant_timing']['max_lag_ms']:.0f} ms)")
sys.exit(1 if alarms else 0)
PY
        ) && ok=1 || ok=0
        echo "$line"
        [ "$ok" = 1 ] || fail=1
    done
done
exit $fail
