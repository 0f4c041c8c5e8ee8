#!/usr/bin/env bash
# The loop applied to the study (issue 5, "Applied to the study"): the calibration on the
# field cone-index summary, then the loop on the same summary with the calibrated base.
# Writes into OUT (default docs/loop-study): calibration/{calibration.json,calibration.md,
# plots/error_surface.svg} and loop/{report.json,report.md,plots/}.
# Usage: benches/loop_study.sh [OUT] [FIDELITY: study|coarse] [THREADS]
# The study grid (5 kn x 8 kn_bar x 2 seeds = 80 cone runs) at study fidelity takes long on
# 2 cores; coarse (balls x1.5) is the stated quick variant.
set -euo pipefail
OUT=${1:-docs/loop-study}
FID=${2:-coarse}
THREADS=${3:-0}
BIN=${SOILBIN:-target/release/soilbin}
mkdir -p "$OUT"
"$BIN" calibrate --measured data/field-cone-index-summary.csv --scenario examples/study-cone.json \
  --out "$OUT/calibration" --seeds 2 --threads "$THREADS" --fidelity "$FID"
# The calibrated base: the best grid point's kn and kn_bar.
python3 - "$OUT" <<'PY'
import json, sys
out = sys.argv[1]
c = json.load(open(f"{out}/calibration/calibration.json"))
b = c["best"]
s = json.load(open("examples/study-cone.json"))
s["soil"]["kn_n_m"] = s["soil"]["ks_n_m"] = b["kn_n_m"]
s["bonds"]["kn_pa_m"] = s["bonds"]["ks_pa_m"] = b["kn_bar_pa_m"]
json.dump(s, open(f"{out}/calibrated-cone.json", "w"), indent=2)
PY
"$BIN" loop --measured data/field-cone-index-summary.csv --scenario "$OUT/calibrated-cone.json" \
  --out "$OUT/loop" --fidelity "$FID" --threads "$THREADS" || true
echo "wrote $OUT/calibration and $OUT/loop"
