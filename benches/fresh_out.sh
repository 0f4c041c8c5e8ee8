# Sourced by the benchmark scripts. `fresh_out DIR MARKER` empties DIR for a new run (its bed
# cache with it, so the timings include building the beds) and marks it with MARKER. A DIR
# that exists without the marker is not an earlier output of that script: it is refused,
# never deleted.
fresh_out() {
  local out=$1 marker=$2
  if [ -e "$out" ] && [ ! -f "$out/$marker" ]; then
    echo "$out exists and is not an earlier output of this script: give another OUT" >&2
    exit 2
  fi
  rm -rf "$out"
  mkdir -p "$out"
  touch "$out/$marker"
}
