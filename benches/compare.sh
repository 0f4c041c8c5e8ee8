#!/usr/bin/env bash
# Peer benchmark: soilbin against LIGGGHTS 3.8 on the canonical bed
# (benches/data/bed.data, law in benches/data/liggghts-bench.in; see
# benches/data/README.md).
#
# Usage (from anywhere):  bash benches/compare.sh
#        bash benches/compare.sh --self-test   (checks the parsers only)
#
# For each thread count T (1 and 2) it runs, REPEATS times and alternating,
#   target/release/soilbin bench --data benches/data/bed.data --steps STEPS --threads T
#   [BONDED=1: the same with --bonded]
#   mpirun -np T liggghts -in benches/data/liggghts-bench.in ... (in a scratch dir)
# soilbin's figure is its last `particle_steps_per_s=<number>` line; LIGGGHTS's
# is N*S/W from its `Loop time of W on P procs for S steps with N atoms` line.
# It prints, one line per thread count,
#   threads=T soilbin=<median> liggghts=<median> ratio=<median of soilbin/liggghts>
#   threads=T soilbin_bonded=<median> ratio_bonded_vs_liggghts=<median ratio>   (BONDED=1)
# where each ratio is the median over repeats of the ratio of the runs made
# side by side in that repeat (runs alternate so slow drift of the machine
# hits both engines alike). Per-run figures go to stderr.
#
# Environment:
#   STEPS=5000       steps per run (both engines)
#   REPEATS=3        runs per engine and thread count
#   THREADS="1 2"    thread / rank counts
#   BONDED=0         1 adds a soilbin --bonded run to each repeat
#   SKIN=0.002       LIGGGHTS neighbour skin [m]
#   SKIP_BUILD=0     1 skips `cargo build --release`
#   SOILBIN_BIN=target/release/soilbin   the soilbin binary to time
#   MPIRUN_ARGS=     extra arguments for mpirun
set -euo pipefail
export LC_ALL=C  # '.' decimal point for printf, awk and sort -g

# ---------------------------------------------------------------- parsers

# Reads soilbin output on stdin; prints the number from its last
# `particle_steps_per_s=<number>` line (spaces and CR tolerated).
parse_soilbin() {
    local line num
    line=$(tr -d '\r' | grep -E '^[[:space:]]*particle_steps_per_s[[:space:]]*=' | tail -n 1 || true)
    if [[ -z "$line" ]]; then
        echo "compare.sh: no 'particle_steps_per_s=' line in soilbin output" >&2
        return 1
    fi
    num=$(printf '%s\n' "$line" | sed -E 's/^[[:space:]]*particle_steps_per_s[[:space:]]*=[[:space:]]*//' \
        | grep -oE '^[+]?([0-9]+([.][0-9]*)?|[.][0-9]+)([eE][-+]?[0-9]+)?' || true)
    if [[ -z "$num" ]] || ! awk -v x="$num" 'BEGIN { exit !(x + 0 > 0) }'; then
        echo "compare.sh: bad soilbin figure in line: $line" >&2
        return 1
    fi
    printf '%s\n' "$num"
}

# Reads LIGGGHTS output on stdin; from its last
# `Loop time of W on P procs for S steps with N atoms` line prints
# "N*S/W S N W" (particle-steps/s first).
parse_liggghts() {
    local line
    line=$(tr -d '\r' | grep -E 'Loop time of ' | tail -n 1 || true)
    if [[ -z "$line" ]]; then
        echo "compare.sh: no 'Loop time of' line in LIGGGHTS output" >&2
        return 1
    fi
    # Fields are found by the words around them, not by position, so a
    # trailing ", finish time ..." (LIGGGHTS) or its absence (LAMMPS) is fine.
    printf '%s\n' "$line" | awk '
        {
            gsub(/,/, " ")
            for (i = 1; i <= NF; i++) {
                if ($i == "of" && $(i - 1) == "time") W = $(i + 1)
                if ($i == "steps" && $(i - 1) ~ /^[0-9]+$/) S = $(i - 1)
                if ($i == "atoms" && $(i - 1) ~ /^[0-9]+$/) N = $(i - 1)
            }
        }
        END {
            if (W == "" || S == "" || N == "" || W + 0 <= 0) {
                print "compare.sh: cannot parse Loop time line: " $0 > "/dev/stderr"
                exit 1
            }
            printf "%.6e %d %d %s\n", N * S / W, S, N, W
        }'
}

# Median of the numbers given as arguments.
median() {
    printf '%s\n' "$@" | sort -g | awk '
        { v[NR] = $1 }
        END {
            if (NR == 0) exit 1
            if (NR % 2) printf "%.6e\n", v[(NR + 1) / 2]
            else printf "%.6e\n", (v[NR / 2] + v[NR / 2 + 1]) / 2
        }'
}

ratio() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.6f\n", a / b }'; }
fmt() { awk -v x="$1" 'BEGIN { printf "%.4g\n", x }'; }

self_test() {
    local fails=0 passes=0 got
    check() { # name expected got
        if [[ "$2" == "$3" ]]; then passes=$((passes + 1))
        else fails=$((fails + 1)); echo "FAIL $1: expected '$2', got '$3'" >&2; fi
    }
    got=$(printf 'setup\nparticle_steps_per_s=1.2e7\n' | parse_soilbin); check soilbin-sci "1.2e7" "$got"
    got=$(printf 'particle_steps_per_s=1\nstep 5000\nparticle_steps_per_s = 5773215.25\r\n' | parse_soilbin)
    check soilbin-last-spaces-crlf "5773215.25" "$got"
    got=$(printf 'particle_steps_per_s=3.5E+06 (20216 particles)\n' | parse_soilbin); check soilbin-trailing "3.5E+06" "$got"
    got=$(printf 'no figure here\n' | parse_soilbin 2>/dev/null || echo ERR); check soilbin-missing "ERR" "$got"
    got=$(printf 'particle_steps_per_s=nan\n' | parse_soilbin 2>/dev/null || echo ERR); check soilbin-nan "ERR" "$got"
    got=$(printf 'particle_steps_per_s=0\n' | parse_soilbin 2>/dev/null || echo ERR); check soilbin-zero "ERR" "$got"
    got=$(printf 'Loop time of 17.5183 on 1 procs for 5000 steps with 20216 atoms, finish time Mon Dec 14 18:26:18 2026\n' \
        | parse_liggghts); check liggghts-line "5.769966e+06 5000 20216 17.5183" "$got"
    got=$(printf 'Loop time of 0 on 1 procs for 0 steps with 20216 atoms\nLoop time of 8.4425 on 2 procs for 5000 steps with 20216 atoms\n' \
        | parse_liggghts); check liggghts-last-lammps-style "1.197276e+07 5000 20216 8.4425" "$got"
    got=$(printf 'ERROR: something\n' | parse_liggghts 2>/dev/null || echo ERR); check liggghts-missing "ERR" "$got"
    got=$(median 3 1 2); check median-odd "2.000000e+00" "$got"
    got=$(median 4 1 3 2); check median-even "2.500000e+00" "$got"
    got=$(median 1.2e7 5.7e6 9e6); check median-sci "9.000000e+06" "$got"
    echo "self-test: $passes passed, $fails failed"
    [[ $fails -eq 0 ]]
}

if [[ "${1:-}" == "--self-test" ]]; then
    self_test
    exit
fi

# ---------------------------------------------------------------- setup

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"

STEPS=${STEPS:-5000}
REPEATS=${REPEATS:-3}
THREADS=${THREADS:-"1 2"}
BONDED=${BONDED:-0}
SKIN=${SKIN:-0.002}
SKIP_BUILD=${SKIP_BUILD:-0}
SOILBIN_BIN=${SOILBIN_BIN:-target/release/soilbin}
read -r -a MPIRUN_EXTRA <<< "${MPIRUN_ARGS:-}"
DATA=$ROOT/benches/data/bed.data
INPUT=$ROOT/benches/data/liggghts-bench.in

as_root() {
    if [[ $(id -u) -eq 0 ]]; then "$@"
    elif command -v sudo > /dev/null; then sudo "$@"
    else echo "compare.sh: need root (or sudo) to run: $*" >&2; return 1; fi
}

apt_updated=0
apt_install() {
    if [[ $apt_updated -eq 0 ]]; then
        as_root apt-get update
        apt_updated=1
    fi
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y "$@"
}

if ! command -v liggghts > /dev/null; then
    echo "compare.sh: liggghts not found; installing the Debian package" >&2
    apt_install liggghts
fi
if ! command -v mpirun > /dev/null; then
    echo "compare.sh: mpirun not found; installing openmpi-bin" >&2
    apt_install openmpi-bin
fi
# Open MPI refuses to run as root without these.
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1

if [[ "$SKIP_BUILD" != 1 ]]; then
    cargo build --release
fi
if [[ ! -x "$SOILBIN_BIN" ]]; then
    echo "compare.sh: soilbin binary '$SOILBIN_BIN' not found or not executable" >&2
    exit 1
fi

SCRATCH=$(mktemp -d "${TMPDIR:-/tmp}/soilbin-compare.XXXXXX")
trap 'rm -rf "$SCRATCH"' EXIT

echo "compare.sh: steps=$STEPS repeats=$REPEATS threads='$THREADS' bonded=$BONDED" \
     "liggghts=$(dpkg-query -W -f='${Version}' liggghts 2>/dev/null || echo unknown)" \
     "cpus=$(nproc)" >&2

# ---------------------------------------------------------------- runs

run_soilbin() { # threads extra-args... ; prints particle-steps/s
    local t=$1; shift
    local out=$SCRATCH/soilbin.out
    if ! "$SOILBIN_BIN" bench --data "$DATA" --steps "$STEPS" --threads "$t" "$@" > "$out" 2>&1; then
        echo "compare.sh: soilbin failed (threads=$t $*); last output:" >&2
        tail -n 20 "$out" >&2
        return 1
    fi
    parse_soilbin < "$out" || { tail -n 20 "$out" >&2; return 1; }
}

run_liggghts() { # ranks ; prints particle-steps/s
    local np=$1 dir fields pps s n w
    dir=$(mktemp -d "$SCRATCH/liggghts.XXXXXX")
    local mpi=(mpirun -np "$np")
    if [[ $np -gt $(nproc) ]]; then
        echo "compare.sh: warning: $np ranks on $(nproc) CPUs (oversubscribed)" >&2
        mpi+=(--oversubscribe)
    fi
    # log.liggghts is written into the working directory: keep it in $dir.
    if ! (cd "$dir" && "${mpi[@]}" "${MPIRUN_EXTRA[@]}" liggghts -in "$INPUT" \
            -var data "$DATA" -var steps "$STEPS" -var skin "$SKIN" > out.txt 2>&1); then
        echo "compare.sh: LIGGGHTS failed (np=$np); last output:" >&2
        tail -n 20 "$dir/out.txt" >&2
        return 1
    fi
    fields=$(parse_liggghts < "$dir/out.txt") || { tail -n 20 "$dir/out.txt" >&2; return 1; }
    read -r pps s n w <<< "$fields"
    if [[ $s -ne $STEPS ]]; then
        echo "compare.sh: warning: LIGGGHTS ran $s steps, asked $STEPS" >&2
    fi
    echo "  liggghts np=$np: $n atoms x $s steps / $w s" >&2
    rm -rf "$dir"
    printf '%s\n' "$pps"
}

summary=()
for t in $THREADS; do
    s_all=() l_all=() b_all=() r_all=() rb_all=()
    for ((rep = 1; rep <= REPEATS; rep++)); do
        s=$(run_soilbin "$t")
        echo "threads=$t repeat=$rep soilbin=$(fmt "$s")" >&2
        if [[ "$BONDED" == 1 ]]; then
            b=$(run_soilbin "$t" --bonded)
            echo "threads=$t repeat=$rep soilbin_bonded=$(fmt "$b")" >&2
        fi
        l=$(run_liggghts "$t")
        echo "threads=$t repeat=$rep liggghts=$(fmt "$l")" >&2
        s_all+=("$s"); l_all+=("$l"); r_all+=("$(ratio "$s" "$l")")
        if [[ "$BONDED" == 1 ]]; then
            b_all+=("$b"); rb_all+=("$(ratio "$b" "$l")")
        fi
    done
    summary+=("threads=$t soilbin=$(fmt "$(median "${s_all[@]}")") liggghts=$(fmt "$(median "${l_all[@]}")") ratio=$(printf '%.3f' "$(median "${r_all[@]}")")")
    if [[ "$BONDED" == 1 ]]; then
        summary+=("threads=$t soilbin_bonded=$(fmt "$(median "${b_all[@]}")") ratio_bonded_vs_liggghts=$(printf '%.3f' "$(median "${rb_all[@]}")")")
    fi
done

printf '%s\n' "${summary[@]}"
