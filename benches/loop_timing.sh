#!/usr/bin/env bash
# How long `soilbin loop` takes on a rolling-tine data set of 6 depths at 2 speeds.
#
# The data are synthetic, made here and never committed: examples/tine-small.json at the
# stated fidelity, run with an effect the loop is not told about (rolling resistance
# mu_r = 0.1) on packing seeds the loop never uses (9001-9012), each force plus 3% noise
# (seeded). Then the loop runs on them and its wall time, run count and runs by stage are
# printed.
#
# Usage: benches/loop_timing.sh [OUT] [RADIUS_FACTOR] [THREADS] [-- extra soilbin loop flags]
#   RADIUS_FACTOR scales tine-small's radius range (1: as given, 5,032 balls; 1.5: the
#   loop's `coarse` fidelity, 1,471 balls). THREADS: runs at once (2 on 2 cores).
#   OUT is emptied first, its bed cache with it, so the time includes building the beds.
#   ACTIVE_ZONE=METRES (environment) gives the base and the data rows `run.active_zone`
#   with that `ahead_m` (README, "Active zone"); unset, none.
set -euo pipefail
POS=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do POS+=("$1"); shift; done
[ "${1:-}" = "--" ] && shift
OUT=${POS[0]:-target/loop-timing}
FACTOR=${POS[1]:-1.5}
THREADS=${POS[2]:-2}
BIN=${SOILBIN:-target/release/soilbin}
[ -x "$BIN" ] || cargo build --release
# A fresh folder and bed cache: the times include building every bed.
. "$(dirname "$0")/fresh_out.sh"
fresh_out "$OUT" .loop-timing
mkdir -p "$OUT/data"
CACHE="$OUT/cache"

python3 - "$OUT" "$FACTOR" "${ACTIVE_ZONE:-}" <<'PY'
import json, sys
out, f, zone = sys.argv[1], float(sys.argv[2]), sys.argv[3]
s = json.load(open("examples/tine-small.json"))
r = s["soil"]["packing"]["radius_m"]
r["min"] *= f
r["max"] *= f
s["name"] = f"tine-small, radius x{f}"
if zone:
    s.setdefault("run", {})["active_zone"] = {"ahead_m": float(zone)}
    s["name"] += f", active zone {zone} m"
json.dump(s, open(f"{out}/base.json", "w"), indent=1)
k = 0
for d in [0.05, 0.06, 0.07, 0.08, 0.09, 0.10]:
    for v in [0.4, 0.8]:
        t = json.loads(json.dumps(s))
        t["seed"] = 9001 + k
        t["tools"][0]["preset"]["depth_m"] = d
        t["tools"][0]["preset"]["speed_m_s"] = v
        t.setdefault("contact", {})["rolling_mu"] = 0.1
        json.dump(t, open(f"{out}/data/row{k:02d}.json", "w"), indent=1)
        k += 1
PY

t0=$(date +%s.%N)
for f in "$OUT"/data/row*.json; do
  "$BIN" run "$f" --out "${f%.json}" --quiet --threads "$THREADS" --cache-dir "$CACHE" \
    >/dev/null 2>> "$OUT/data.log"
done
t1=$(date +%s.%N)

python3 - "$OUT" <<'PY'
import json, sys, random, glob
out = sys.argv[1]
rng = random.Random(20261215)
rows = []
for f in sorted(glob.glob(f"{out}/data/row*.json")):
    s = json.load(open(f))
    res = json.load(open(f[:-5] + "/result.json"))["summary"]
    p = s["tools"][0]["preset"]
    dr, ve = res["draft_n"]["mean"], res["vertical_n"]["mean"]
    sd = 0.03 * max(abs(dr), abs(ve))
    rows.append((p["depth_m"], p["speed_m_s"], dr + rng.gauss(0, sd), sd, ve + rng.gauss(0, sd), sd))
with open(f"{out}/tine.csv", "w") as fh:
    fh.write("depth_m,speed_m_s,draft_n,draft_n_sd,vertical_n,vertical_n_sd\n")
    for r in rows:
        fh.write(",".join(repr(x) for x in r) + "\n")
json.dump({
    "tool": "AerWay rolling tine (examples/tine-small.json)",
    "soil": "DEM bed (synthetic, for timing the loop)",
    "units": {"depth_m": "m", "speed_m_s": "m/s", "draft_n": "N", "draft_n_sd": "N",
              "vertical_n": "N", "vertical_n_sd": "N"},
    "source": "soilbin runs of the base with rolling_mu 0.1 on packing seeds 9001-9012, plus 3% noise: synthetic, for timing",
    "sd": {c: {"method": "synthetic", "text": "3% of the row's larger force"}
           for c in ["draft_n_sd", "vertical_n_sd"]},
}, open(f"{out}/tine.json", "w"), indent=1)
PY

t2=$(date +%s.%N)
"$BIN" loop --measured "$OUT/tine.csv" --scenario "$OUT/base.json" --out "$OUT/loop" \
  --threads "$THREADS" --cache-dir "$CACHE" "$@" 2> "$OUT/loop.log" || { tail -5 "$OUT/loop.log"; exit 1; }
t3=$(date +%s.%N)

python3 - "$OUT" "$t0" "$t1" "$t2" "$t3" "$FACTOR" "$THREADS" "$*" <<'PY'
import json, sys
out, t0, t1, t2, t3 = sys.argv[1], *map(float, sys.argv[2:6])
rep = json.load(open(f"{out}/loop/report.json"))
fid = rep.get("fidelity", {})
print(f"data set: 12 rows (6 depths x 2 speeds), made in {t1 - t0:.0f} s")
print(f"fidelity: radius x{sys.argv[6]} of tine-small: radius {fid.get('radius_m')}, "
      f"bin {fid.get('bin_lo_m')} to {fid.get('bin_hi_m')} m, travel {fid.get('travel_m')} m")
print(f"loop flags: --threads {sys.argv[7]} {sys.argv[8]}")
base = json.load(open(f"{out}/base.json"))
print(f"active zone: {json.dumps(base.get('run', {}).get('active_zone'))}")
print(f"verdict: {rep['verdict']}; effect: {json.dumps(rep.get('effect'))[:200]}")
print(f"runs: {rep['runs']} (by stage {json.dumps(rep.get('runs_by_stage'))}); "
      f"DEM scenarios executed {fid.get('dem_runs_executed')}")
print(f"loop_wall_s={t3 - t2:.0f}")
PY
