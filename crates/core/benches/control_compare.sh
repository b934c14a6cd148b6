#!/usr/bin/env bash
# Run the control-step bench (flags passed through, e.g. --sweep --json), then the independent
# quadprog comparison on the QPs it wrote. Exits non-zero when they disagree by more than 1e-3 %.
set -euo pipefail
root="$(cd "$(dirname "$0")/../../.." && pwd)"
cd "$root"
rm -f target/tmp/control_qp_*.json
cargo bench -p filmcd-core --bench control_step -- "$@"
shopt -s nullglob
files=(target/tmp/control_qp_*.json)
python3 crates/core/benches/control_qp_compare.py "${files[@]}"
