#!/usr/bin/env bash
# The loop's coarse fidelity against the study-size run, at two points: the study's tine
# (examples/study-tine.json, 0.4 m/s, 0 deg) at 75 and 150 mm, two packing seeds each, at
# the study's ball size (radius 10-20 mm) and at the loop's `coarse` fidelity (radii x1.5),
# bin and travel as given. Prints a Markdown table of the mean draft and vertical force over
# whole passes (mean +- sd between seeds) and the wall time of each set.
# Usage: benches/fidelity_compare.sh [OUT] [THREADS]
set -euo pipefail
OUT=${1:-target/fidelity-compare}
THREADS=${2:-0}
BIN=${SOILBIN:-target/release/soilbin}
[ -x "$BIN" ] || cargo build --release
# A fresh folder and bed cache: the times include building every bed.
. "$(dirname "$0")/fresh_out.sh"
fresh_out "$OUT" .fidelity-compare
python3 - "$OUT" <<'PY'
import json, sys
out = sys.argv[1]
for name, f in [("study", 1.0), ("coarse", 1.5)]:
    s = json.load(open("examples/study-tine.json"))
    r = s["soil"]["packing"]["radius_m"]
    r["min"] *= f
    r["max"] *= f
    json.dump(s, open(f"{out}/{name}-base.json", "w"), indent=1)
    json.dump({"kind": "sweep", "name": f"study tine at fidelity {name}",
               "base_path": f"{name}-base.json",
               "vary": {"tools.0.preset.depth_m": [0.075, 0.15]}, "replicates": 2},
              open(f"{out}/{name}.json", "w"), indent=1)
PY
for name in coarse study; do
  t0=$(date +%s.%N)
  "$BIN" run "$OUT/$name.json" --out "$OUT/$name" --quiet --threads "$THREADS" \
    --cache-dir "$OUT/cache" 2> "$OUT/$name.log" >/dev/null
  t1=$(date +%s.%N)
  echo "$name $t0 $t1" >> "$OUT/times"
done
python3 - "$OUT" <<'PY'
import json, sys, glob, statistics as st
out = sys.argv[1]
times = {l.split()[0]: float(l.split()[2]) - float(l.split()[1]) for l in open(f"{out}/times")}
rows = {}
for name in ["study", "coarse"]:
    for f in sorted(glob.glob(f"{out}/{name}/points/**/result.json", recursive=True)):
        r = json.load(open(f))
        s = r["summary"]
        d = r["provenance"]["scenario"]["tools"][0]["preset"]["depth_m"]
        rows.setdefault((d, name), []).append((s["draft_n"]["mean"], s["vertical_n"]["mean"], s["balls"]))
def ms(v):
    return f"{st.mean(v):.1f} ± {st.stdev(v):.1f}" if len(v) > 1 else f"{v[0]:.1f}"
print("| depth [mm] | fidelity | balls | draft [N] | vertical [N] | draft coarse / study |")
print("|---|---|---|---|---|---|")
for d in sorted({k[0] for k in rows}):
    ref = st.mean(x[0] for x in rows[(d, "study")])
    for name in ["study", "coarse"]:
        v = rows[(d, name)]
        ratio = st.mean(x[0] for x in v) / ref if ref else float("nan")
        print(f"| {d*1000:.0f} | {name} | {v[0][2]} | {ms([x[0] for x in v])} | {ms([x[1] for x in v])} | {ratio:.2f} |")
for k, t in times.items():
    print(f"wall {k}: {t:.0f} s (4 runs, beds built once per seed)")
PY
