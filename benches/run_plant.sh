#!/usr/bin/env bash
# Plant speed in one run: the criterion bench `plant` (RK4 reference and leapfrog, the gear standing
# on the 20 degree slope with four feet in contact) beside MuJoCo's mj_step on the same gear
# (benches/mujoco/landing_gear.xml; `python3 -m pip install mujoco`), then, if valgrind is
# installed, callgrind instruction counts per simulated second (independent of the machine's load).
#
#   benches/run_plant.sh                 # this tree
#   BASE=<git rev> benches/run_plant.sh  # also the criterion bench of <rev>, built in a temp dir
#   BASE_TREE=<dir> benches/run_plant.sh # the same for a checkout already built in <dir>/target
#
# Prints steps/s (1 ms steps; 1000 steps = one simulated second) of each and the ratios.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
target=${CARGO_TARGET_DIR:-$root/target}
measure=${MEASURE_S:-3}

# criterion's "time: [low mid high]" of bench $2 in log $1, in seconds (the middle estimate).
crit_time() {
  awk -v name="$2" '
    index($0, name) == 1 { hit = 1 }
    hit && /time:/ {
      for (k = 1; k <= NF; k++) if ($k == "time:") break
      v = $(k + 3); u = $(k + 4)
      f = (u == "ns") ? 1e-9 : (u == "µs" || u == "us") ? 1e-6 : (u == "ms") ? 1e-3 : 1
      printf "%.9g\n", v * f; exit
    }' "$1"
}

run_criterion() { # dir log
  (cd "$1" && cargo bench -q -p landing-gear-hil --bench plant -- \
    --warm-up-time 1 --measurement-time "$measure" 2>&1) >"$2"
}

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

if [[ -n "${BASE:-}" ]]; then
  echo "== building the plant bench of $BASE (temp dir)"
  mkdir -p "$tmp/base"
  git archive "$BASE" | tar -x -C "$tmp/base"
  BASE_TREE="$tmp/base"
fi
if [[ -n "${BASE_TREE:-}" ]]; then
  BASE=${BASE:-$BASE_TREE}
  echo "== criterion, before: $BASE"
  CARGO_TARGET_DIR="$BASE_TREE/target" run_criterion "$BASE_TREE" "$tmp/base.log"
fi
echo "== criterion: cargo bench -p landing-gear-hil --bench plant"
run_criterion "$root" "$tmp/head.log"
echo "== mujoco: python3 benches/mujoco/plant_bench.py"
if python3 -c 'import mujoco' 2>/dev/null; then
  python3 benches/mujoco/plant_bench.py 20000 5 | tee "$tmp/mujoco.log"
else
  echo "mujoco not installed (python3 -m pip install mujoco): skipped"
  : >"$tmp/mujoco.log"
fi
mj=$(awk '$2 == "euler" { print $3 }' "$tmp/mujoco.log")

echo
echo "== steps/s (one core, 1 ms steps; per simulated second = 1000 steps)"
printf '%-34s %12s %14s %12s\n' "what" "steps/s" "us/sim. s" "vs MuJoCo"
row() { # label seconds-per-simulated-second
  local label=$1 t=$2
  [[ -z "$t" ]] && { printf '%-34s %12s\n' "$label" "n/a"; return; }
  awk -v l="$label" -v t="$t" -v mj="${mj:-}" 'BEGIN {
    r = 1000 / t
    ratio = (mj != "") ? sprintf("%.2fx", r / mj) : "-"
    printf "%-34s %12.0f %14.1f %12s\n", l, r, t * 1e6, ratio }'
}
if [[ -n "${BASE:-}" ]]; then
  row "before ($BASE) rk4" "$(crit_time "$tmp/base.log" "plant 1 simulated second")"
fi
row "rk4 (reference)" "$(crit_time "$tmp/head.log" "plant 1 simulated second rk4")"
row "leapfrog" "$(crit_time "$tmp/head.log" "plant 1 simulated second leapfrog")"
[[ -n "${mj:-}" ]] && printf '%-34s %12.0f %14.1f %12s\n' "mujoco mj_step (euler)" "$mj" \
  "$(awk -v m="$mj" 'BEGIN { print 1e9 / m }')" "1.00x"
echo "target: 2,000,000 steps/s (500 us per simulated second)"

if command -v valgrind >/dev/null; then
  echo
  echo "== callgrind: instructions per simulated second (hil/examples/plant_seconds, 2 s minus 1 s)"
  cargo build -q --release -p landing-gear-hil --example plant_seconds
  exe="$target/release/examples/plant_seconds"
  count() { # integrator seconds
    valgrind --tool=callgrind --callgrind-out-file=/dev/null "$exe" "$1" "$2" 2>&1 |
      awk '/refs:/ { gsub(",", "", $4); print $4 }'
  }
  for i in rk4 leapfrog; do
    a=$(count "$i" 1); b=$(count "$i" 2)
    awk -v i="$i" -v a="$a" -v b="$b" 'BEGIN { printf "%-10s %14.0f instructions per simulated second\n", i, b - a }'
  done
fi
