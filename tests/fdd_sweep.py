#!/usr/bin/env python3
"""Every die bolt of the shipped 49-zone line in turn, each fault kind: is it named, and when.

    python3 tests/fdd_sweep.py [--jobs 2] [--out target/fdd-sweep]

As tests/hil_fdd.rs does it, on the binaries of the test build: a fault-free run with seed 1
(5500 s, recorded) and `filmcd fdd design --record` on it; then per bolt, with disturbance seed
2 + bolt % 3, a 2400 s run (`filmcd demo --lockstep`) with
  - stuck: the bolt stuck from 1500 s and a 1 % CD step shaped like its response from 1600 s
    (bolts 2..48: an edge zone is never moved, so a stuck edge bolt never shows);
  - dead: its element dead from 1500 s (bolts 1..49, the edge zones too).
A run is `correct` when the first fault alarm annunciated after the onset is `actuator-fault`
naming the bolt, `wrong` when it names another zone or the gauge, `missed` with none; the
detection time counts from the fault's first chance to show (stuck: the step; dead: the
onset). Fault alarms annunciated before the onset are false alarms. Prints one line per run
and the summary table for BENCHMARKS.md; keeps the JSON summaries in the output folder.
"""

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

ZONES = 49
TRAVERSE_S = 21.4
ONSET_S, STEP_S, FAULTY_S, CLEAN_S = 1500.0, 1600.0, 2400.0, 5500.0
FAULTS = ("actuator-fault", "gauge-fault")
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(REPO, "target", "debug", "filmcd")


def demo(work, seed, duration, extra):
    cmd = [BIN, "demo", "--lockstep", "--json", "--time-scale", "100", "--zones", str(ZONES),
           "--seed", str(seed), "--duration", str(duration),
           "--config-dir", os.path.join(REPO, "runtime-config"), "--work-dir", work] + extra
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"demo failed ({out.returncode}) in {work}:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def scenario(path, kind, bolt):
    events = [f'[[event]]\nkind = "{kind}"\nstart_s = {ONSET_S}\nbolt = {bolt}\n']
    if kind == "stuck-bolt":
        events.append(f'[[event]]\nkind = "cd-step"\nstart_s = {STEP_S}\nbolt = {bolt}\n'
                      'amplitude_pct = 1.0\n')
    with open(path, "w") as f:
        f.write(f'name = "sweep-{kind}-{bolt}"\nseed = 3\n' + "".join(events))


def judge(v, bolt, shows_s):
    faults = [a for a in v["alarms"]
              if a["name"] in FAULTS and a["raised_as"] != "suppressed"]
    false = [a for a in faults if a["raised_s"] < ONSET_S]
    after = [a for a in faults if a["raised_s"] >= ONSET_S]
    if not after:
        return "missed", None, false
    a = after[0]
    ok = a["name"] == "actuator-fault" and a["zone"] == bolt
    return ("correct" if ok else "wrong"), (a["raised_s"] - shows_s) / TRAVERSE_S, false, a


def run_one(out, design, kind, bolt):
    seed = 2 + bolt % 3
    tag = f"{kind}-{bolt}"
    scen = os.path.join(out, f"{tag}.toml")
    scenario(scen, kind, bolt)
    v = demo(os.path.join(out, tag), seed, FAULTY_S, ["--scenario", scen, "--fdd-design", design])
    with open(os.path.join(out, f"{tag}.json"), "w") as f:
        json.dump(v, f)
    shows = STEP_S if kind == "stuck-bolt" else ONSET_S
    verdict, *rest = judge(v, bolt, shows)
    return kind, bolt, seed, verdict, rest


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(REPO, "target", "fdd-sweep"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    subprocess.run(["cargo", "test", "--workspace", "--locked", "--test", "hil_fdd", "--no-run",
                    "-q"], cwd=REPO, check=True, stdout=subprocess.DEVNULL)
    rec, design = os.path.join(a.out, "clean.rec"), os.path.join(a.out, "design.toml")
    clean = demo(os.path.join(a.out, "clean"), 1, CLEAN_S, ["--record", rec])
    if clean["alarms"]:
        sys.exit(f"the fault-free run raised alarms: {clean['alarms']}")
    subprocess.run([BIN, "fdd", "design", "--config", os.path.join(a.out, "clean", "line.toml"),
                    "--record", rec, "--out", design, "--traverse-s", str(TRAVERSE_S)],
                   cwd=REPO, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    jobs = [("stuck-bolt", b) for b in range(2, ZONES)] + [("dead-element", b)
                                                          for b in range(1, ZONES + 1)]
    with ThreadPoolExecutor(a.jobs) as pool:
        results = list(pool.map(lambda j: run_one(a.out, design, *j), jobs))
    table = {}
    for kind, bolt, seed, verdict, rest in results:
        t = rest[0] if rest else None
        false = rest[1] if len(rest) > 1 else []
        named = rest[2] if len(rest) > 2 else None
        print(f"{kind} bolt {bolt} seed {seed}: {verdict}"
              + (f" after {t:.1f} traverses" if t is not None else "")
              + (f" (named {named['name']} zone {named['zone']})" if verdict == "wrong" else "")
              + (f"; false alarms before the onset: {false}" if false else ""))
        row = table.setdefault(kind, {"runs": 0, "correct": 0, "wrong": 0, "missed": 0,
                                      "times": [], "false": 0})
        row["runs"] += 1
        row[verdict] += 1
        row["false"] += len(false)
        if verdict == "correct":
            row["times"].append(t)
    print("\n| fault | bolts | correct zone | wrong zone | missed | traverses to the alarm: "
          "median / max | false alarms before the onset |")
    print("|---|---|---|---|---|---|---|")
    for kind, bolts in (("stuck-bolt", "2–48"), ("dead-element", "1–49")):
        r = table[kind]
        ts = sorted(r["times"])
        med = ts[len(ts) // 2] if ts else float("nan")
        mx = ts[-1] if ts else float("nan")
        print(f"| {kind} | {bolts} | {r['correct']} | {r['wrong']} | {r['missed']} | "
              f"{med:.1f} / {mx:.1f} | {r['false']} |")
    bad = sum(table[k]["wrong"] + table[k]["missed"] + table[k]["false"] for k in table)
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
