#!/usr/bin/env bash
# Runtime-core benchmarks: cycle start latency of filmcd's Scheduler against cyclictest at the
# same period and SCHED_FIFO priority, idle and under `stress-ng --cpu 2`, then the iceoryx2
# hop of the LaneProfile (and of the small Stats payload, for iceoryx2's fixed cost), each
# copied by value and written/read in place, back to back. Prints markdown tables; raw outputs
# go to $OUT.
#
# Usage (as root, from anywhere): benches/run-core-benches.sh
# Environment: PRIO (default 80; 0 = normal scheduler), CYCLES_1MS (5000), CYCLES_10MS (1000),
#              HOPS (100000), OUT (target/core-benches), MODE (back-to-back | concurrent),
#              REPS (8: repetitions per setting; back to back they alternate who runs first).
#
# Statistic: this VM stalls one vCPU at a time for a second or two now and then (hundreds of
# wake-ups at 10-1000 µs); whichever side sits on that vCPU then gets a p99 several times its
# usual one, in either mode. A pooled p99 over all repetitions mostly says whether such a stall
# hit, so the ratio is taken between the medians of the per-repetition p99s, which a stall in
# fewer than half the repetitions does not move. Pooled percentiles are printed alongside.
#
# Method: for each (period, load) our bench and cyclictest run back to back by default (who
# runs first alternates between repetitions), so neither disturbs the other; MODE=concurrent
# runs them side by side instead, so both see the same host and neighbour disturbances (each
# thread sleeps > 97 % of the time, so they barely meet). cyclictest runs with -v -N, which
# prints every loop's latency in ns, so both sides get exact nearest-rank percentiles over all
# loops (its -h histogram has 1 µs buckets). Both wake with absolute clock_nanosleep on
# CLOCK_MONOTONIC and both mlockall. /dev/cpu_dma_latency is held at 0 for the whole script, as
# cyclictest does on its own, so idle states are the same for both.
set -euo pipefail
cd "$(dirname "$0")/.."

PRIO=${PRIO:-80}
CYCLES_1MS=${CYCLES_1MS:-5000}
CYCLES_10MS=${CYCLES_10MS:-1000}
HOPS=${HOPS:-100000}
OUT=${OUT:-target/core-benches}
MODE=${MODE:-back-to-back}
REPS=${REPS:-8}
[[ $MODE == back-to-back || $MODE == concurrent ]] || { echo "MODE must be back-to-back or concurrent" >&2; exit 2; }
[[ $REPS =~ ^[1-9][0-9]*$ ]] || { echo "REPS must be a whole number >= 1, got $REPS" >&2; exit 2; }
mkdir -p "$OUT"

if ! command -v cyclictest >/dev/null || ! command -v stress-ng >/dev/null; then
    apt-get update
    DEBIAN_FRONTEND=noninteractive apt-get install -y rt-tests stress-ng
fi

STRESS_PID=""
cleanup() {
    if [[ -n "$STRESS_PID" ]]; then kill "$STRESS_PID" 2>/dev/null || true; wait "$STRESS_PID" 2>/dev/null || true; fi
}
trap cleanup EXIT

# The bench binary's path, from cargo's artifact messages (the package's bin is listed too).
bench_exe() {
    cargo bench -p filmcd --bench "$1" --no-run --message-format=json 2>/dev/null |
        grep '"kind":\["bench"\]' | grep "\"name\":\"$1\"" |
        grep -o '"executable":"[^"]*"' | tail -1 | cut -d'"' -f4
}
CYCLE_EXE=$(bench_exe cycle_latency)
HOP_EXE=$(bench_exe ipc_hop)
STATS_EXE=$(bench_exe stats_summary)
[[ -x "$CYCLE_EXE" && -x "$HOP_EXE" && -x "$STATS_EXE" ]] || { echo "bench build failed" >&2; exit 1; }

# Nearest-rank p50 p99 p99.9 max (µs) of ns values on stdin; same rule as the Rust benches.
quantiles() {
    sort -n | awk '{v[NR]=$1} END {
        n=NR; split("0.5 0.99 0.999 1", q, " ");
        for (i=1;i<=4;i++) { r=q[i]*n; k=(r==int(r))?r:int(r)+1; if (k<1) k=1; printf "%.2f ", v[k]/1000 }
        printf "%d\n", n }'
}

# Hypervisor steal (time our vCPUs were runnable but not running) since the last call, in %:
# on a VM it, not Linux, is what puts milliseconds into the tail.
STEAL_LAST=""
steal_pct() {
    local now
    now=$(awk '/^cpu / {print $9, $2+$3+$4+$5+$6+$7+$8+$9}' /proc/stat)
    if [[ -n "$STEAL_LAST" ]]; then
        awk -v a="$STEAL_LAST" -v b="$now" 'BEGIN { split(a, x, " "); split(b, y, " ");
            d = y[2] - x[2]; printf "%.1f", (d > 0 ? 100 * (y[1] - x[1]) / d : 0) }'
    fi
    STEAL_LAST=$now
}
load1() { cut -d' ' -f1 /proc/loadavg; }
# Median of numbers on stdin (mean of the middle two for an even count).
median() { sort -g | awk '{v[NR]=$1} END { if (NR % 2) print v[(NR+1)/2]; else printf "%.2f\n", (v[NR/2]+v[NR/2+1])/2 }'; }

if [[ -w /dev/cpu_dma_latency ]]; then
    exec 3>/dev/cpu_dma_latency
    printf '\0\0\0\0' >&3
    DMA="held at 0 µs"
else
    DMA="not available"
fi
if [[ "$PRIO" -gt 0 ]] && chrt -f "$PRIO" true 2>/dev/null; then FIFO="granted"; else FIFO="NOT granted"; fi

echo "## Machine"
echo
echo "- nproc: $(nproc); CPU: $(lscpu | grep 'Model name' | sed 's/Model name: *//')"
echo "- kernel: $(uname -r) ($(uname -v | grep -o 'PREEMPT[_A-Z]*' | head -1))"
echo "- load before: $(uptime | sed 's/.*load average: //')"
echo "- SCHED_FIFO $PRIO: $FIFO; /dev/cpu_dma_latency: $DMA"
echo

ROWS=()
OVH=()
for period in 1000 10000; do
    cycles=$([[ $period == 1000 ]] && echo "$CYCLES_1MS" || echo "$CYCLES_10MS")
    for load in none stress; do
        tag="p${period}-${load}"
        if [[ $load == stress ]]; then
            stress-ng --cpu 2 --timeout 1800s >"$OUT/stress-$tag.log" 2>&1 &
            STRESS_PID=$!
            sleep 2
        fi
        steal_pct >/dev/null
        # Leftovers of an earlier run with more repetitions must not be counted.
        rm -f "$OUT"/ours-"$tag"-r*.* "$OUT"/cyclictest-"$tag"-r*.*
        : >"$OUT/ours-$tag.ns"
        : >"$OUT/cyclictest-$tag.ns"
        REP_RATIOS=()
        O99S=()
        C99S=()
        for rep in $(seq 1 "$REPS"); do
            ours=("$CYCLE_EXE" --period-us "$period" --cycles "$cycles" --priority "$PRIO"
                --raw "$OUT/ours-$tag-r$rep.ns")
            ct=(cyclictest -t1 -p "$PRIO" -i "$period" -l "$cycles" -m -q -N -v)
            if [[ $MODE == concurrent ]]; then
                "${ours[@]}" >"$OUT/ours-$tag-r$rep.txt" 2>&1 &
                OURS_PID=$!
                "${ct[@]}" >"$OUT/cyclictest-$tag-r$rep.txt" 2>&1
                wait "$OURS_PID"
            elif (( rep % 2 == 1 )); then
                "${ours[@]}" >"$OUT/ours-$tag-r$rep.txt" 2>&1
                "${ct[@]}" >"$OUT/cyclictest-$tag-r$rep.txt" 2>&1
            else
                # Alternate the order so neither side always runs first after a load change.
                "${ct[@]}" >"$OUT/cyclictest-$tag-r$rep.txt" 2>&1
                "${ours[@]}" >"$OUT/ours-$tag-r$rep.txt" 2>&1
            fi
            awk -F: 'NF==3 {print $3+0}' "$OUT/cyclictest-$tag-r$rep.txt" >"$OUT/cyclictest-$tag-r$rep.ns"
            cat "$OUT/ours-$tag-r$rep.ns" >>"$OUT/ours-$tag.ns"
            cat "$OUT/cyclictest-$tag-r$rep.ns" >>"$OUT/cyclictest-$tag.ns"
            read -r _ o99 _ < <(quantiles <"$OUT/ours-$tag-r$rep.ns")
            read -r _ c99 _ < <(quantiles <"$OUT/cyclictest-$tag-r$rep.ns")
            O99S+=("$o99")
            C99S+=("$c99")
            REP_RATIOS+=("$(awk -v a="$o99" -v b="$c99" 'BEGIN { if (b > 0) printf "%.2f", a/b; else print "n/a" }')")
        done
        steal=$(steal_pct)
        la=$(load1)
        if [[ $load == stress ]]; then cleanup; STRESS_PID=""; fi

        # Pooled percentiles over all repetitions (same nearest-rank rule on both sides); the
        # scheduler-overhead figures are from the first repetition.
        res=$(grep '^RESULT' "$OUT/ours-$tag-r1.txt")
        get() { sed -n "s/.* $1=\([^ ]*\).*/\1/p" <<<"$res"; }
        read -r o50 o99 o999 omax on < <(quantiles <"$OUT/ours-$tag.ns")
        read -r c50 c99 c999 cmax cn < <(quantiles <"$OUT/cyclictest-$tag.ns")
        o99med=$(printf '%s\n' "${O99S[@]}" | median)
        c99med=$(printf '%s\n' "${C99S[@]}" | median)
        ratio=$(awk -v a="$o99med" -v b="$c99med" 'BEGIN { if (b > 0) printf "%.2f", a/b; else print "n/a" }')
        overruns=$(cat "$OUT"/ours-"$tag"-r*.txt | sed -n 's/^RESULT.* overruns=\([0-9]*\).*/\1/p' | awk '{s += $1} END {print s + 0}')
        ROWS+=("| $((period / 1000)) ms | $load | $la | $steal | $on/$cn | $o50 | $o99med | $o99 | $o999 | $omax | $c50 | $c99med | $c99 | $c999 | $cmax | **$ratio** | ${REP_RATIOS[*]} | $overruns |")
        OVH+=("| $((period / 1000)) ms | $load | $(get plain_p50_us) | $(get plain_p99_us) | $(get refresh_p50_us) | $(get refresh_max_us) | $(get busy_p99_us) |")
    done
done

echo "## Cycle start latency, µs (SCHED_FIFO $PRIO, $MODE, $REPS repetitions; ct = cyclictest)"
echo
echo "load: none = only the other users of the machine, stress = plus stress-ng --cpu 2; load1 and steal % over the repetitions;"
echo "p99 med = median of the per-repetition p99s; the other percentiles are pooled over all repetitions"
echo
echo "| period | stress-ng | load1 | steal % | samples ours/ct | ours p50 | ours p99 med | ours p99 pooled | ours p99.9 | ours max | ct p50 | ct p99 med | ct p99 pooled | ct p99.9 | ct max | p99 med ours/ct | per repetition | our overruns |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
printf '%s\n' "${ROWS[@]}"
echo
echo "## Scheduler time per cycle with four empty tasks, µs (wake → next sleep)"
echo
echo "| period | stress-ng | p50 | p99 | stats cycles p50 (one p99 refresh) | stats cycles max | p99 all cycles |"
echo "|---|---|---|---|---|---|---|"
printf '%s\n' "${OVH[@]}"
echo

echo "## iceoryx2 hop (send → payload read), µs"
echo
echo "| stress-ng | payload | mode | threads | load1 | steal % | hops | p50 | p99 |"
echo "|---|---|---|---|---|---|---|---|---|"
for load in none stress; do
    if [[ $load == stress ]]; then
        stress-ng --cpu 2 --timeout 900s >"$OUT/stress-hop.log" 2>&1 &
        STRESS_PID=$!
        sleep 2
    fi
    for run in "0 lane-profile" "0 stats" "$PRIO lane-profile" "$PRIO stats"; do
        for mode in copy in-place; do
            read -r prio payload <<<"$run"
            [[ $prio == 0 ]] && sched="normal" || sched="FIFO $prio, pinned 0/1"
            steal_pct >/dev/null
            f="$OUT/hop-$load-$payload-$mode-p$prio.txt"
            "$HOP_EXE" --hops "$HOPS" --priority "$prio" --payload "$payload" --mode "$mode" >"$f" 2>&1
            steal=$(steal_pct)
            res=$(grep '^RESULT' "$f")
            get() { sed -n "s/.* $1=\([^ ]*\).*/\1/p" <<<"$res"; }
            echo "| $load | $payload ($(get bytes) B) | $mode | $sched | $(load1) | $steal | $(get hops) | $(get hop_p50_us) | $(get hop_p99_us) |"
        done
    done
    if [[ $load == stress ]]; then cleanup; STRESS_PID=""; fi
done
echo
echo "## Timing statistics on the cycle thread (10 HDR histograms), µs"
echo
"$STATS_EXE" | tee "$OUT/stats-summary.txt" | grep '^|'
echo
echo "- load after: $(uptime | sed 's/.*load average: //')"
echo "- raw outputs: $OUT/"
