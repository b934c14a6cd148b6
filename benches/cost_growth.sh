#!/usr/bin/env bash
# Cost against line size (BENCHMARKS.md "Cost growth"): the IMC control step, the lane mapping of
# one traverse, the fault monitor's residual evaluation per traverse and the first-principles
# line's 1 s step, each at 49, 100, 200 and 300 zones (lanes 5 × zones), from the benches'
# own `--sweep --json` runs; prints one markdown table with the fitted exponents. Raw JSON goes to
# $OUT (default target/cost-growth).
#
# Statistic (chosen before measuring): the p50 of the thread's CPU time per unit of work — a
# median that the shared machine's time slices do not move (the wall-clock p50 beside it) —
# and the exponent k of cost ∝ zones^k by log-log least squares over the four sizes.
#
# Usage: benches/cost_growth.sh   (CARGO_NET_OFFLINE=true where the registry is unreachable)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-target/cost-growth}
mkdir -p "$OUT"
cargo bench --locked -p filmcd-core --bench control_step -- --sweep --json \
    >"$OUT/control_step.json" 2>"$OUT/control_step.log"
cargo bench --locked -p filmcd-core --bench lanemap -- --sweep --json \
    >"$OUT/lanemap.json" 2>"$OUT/lanemap.log"
cargo bench --locked -p filmcd-core --bench fdd -- --sweep --json \
    >"$OUT/fdd.json" 2>"$OUT/fdd.log"
cargo bench --locked -p filmcd-plant --bench line_models -- --sweep --json \
    >"$OUT/line_models.json" 2>"$OUT/line_models.log"
python3 - "$OUT" <<'EOF'
import json, math, sys
out = sys.argv[1]
def load(name):
    # cargo bench prints the bench's own line last.
    with open(f"{out}/{name}.json") as f:
        return json.loads(f.read().strip().splitlines()[-1])
def slope(x, y):
    lx, ly = [math.log(v) for v in x], [math.log(v) for v in y]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sum((a - mx) ** 2 for a in lx)
rows = []
c = load("control_step")["sizes"]
rows.append(("IMC control step (QP)", "ms", [(s["zones"], s["imc"]["cpu"]["p50"], s["imc"]["p50"]) for s in c]))
rows.append(("industrial control step", "ms", [(s["zones"], s["industrial"]["cpu"]["p50"], s["industrial"]["p50"]) for s in c]))
l = load("lanemap")["sizes"]
rows.append(("lane mapping, one traverse", "µs", [(s["zones"], s["cpu"]["p50"], s["p50"]) for s in l]))
d = load("fdd")["sizes"]
rows.append(("residual evaluation, one traverse", "µs", [(s["zones"], s["eval_cpu_us"]["p50"], s["eval_p50_us"]) for s in d]))
rows.append(("fault-monitor design (once)", "s", [(s["zones"], s["design_s"], s["design_s"]) for s in d]))
f = load("line_models")["sizes"]
rows.append(("first-principles line, 1 s step", "ms", [(s["zones"], s["cpu_ms"]["p50"], s["wall_ms"]["p50"]) for s in f]))
zones = [z for z, _, _ in rows[0][2]]
print("| part | unit | " + " | ".join(f"{z} zones" for z in zones) + " | exponent |")
print("|---|---|" + "---:|" * (len(zones) + 1))
for name, unit, pts in rows:
    assert [z for z, _, _ in pts] == zones, (name, pts)
    cells = " | ".join(f"{cpu:.4g} ({wall:.4g})" for _, cpu, wall in pts)
    k = slope([z for z, _, _ in pts], [cpu for _, cpu, _ in pts])
    print(f"| {name} | {unit} | {cells} | {k:.2f} |")
print()
print("Cells: CPU p50 (wall p50). Design: one wall-clock time per size.")
EOF
