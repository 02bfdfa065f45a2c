#!/usr/bin/env bash
# The README's benchmark table in one run: every figure beside its anchor (MuJoCo, the wire limit,
# the ROBOTIS Python SDK) and its target (issue 11). Needs a release build; MuJoCo
# (`python3 -m pip install mujoco`) and `dynamixel-sdk` for the anchors (skipped if missing).
#
#   benches/run.sh            # about 6 minutes on the 2-core machine
#
# Parts: benches/run_plant.sh (plant steps/s beside MuJoCo), `cargo bench --bench landing`, `sweep`,
# `cargo bench --bench daemon_cycle` (memory and ptys, USB latency timer), benches/dxl_sdk_cycle.py
# against `landing-gear sim --bus-timing` (the Python peer on the same pty), and
# `cargo bench --bench cycle_latency` (frame-to-goals latency and jitter on ptys, 10^4 cycles).
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
sim_pid=""
cleanup() {
  [[ -n "$sim_pid" ]] && kill "$sim_pid" 2>/dev/null || true
  rm -rf "$tmp"
}
trap cleanup EXIT

# criterion's middle estimate of bench $2 in log $1, in seconds.
crit() {
  awk -v name="$2" '
    $0 == name { hit = 1; next }
    index($0, name) == 1 && substr($0, length(name) + 1, 1) == " " && /time:/ { hit = 1 }
    hit && /time:/ {
      for (k = 1; k <= NF; k++) if ($k == "time:") break
      v = $(k + 3); u = $(k + 4)
      f = (u == "ns") ? 1e-9 : (u == "µs" || u == "us") ? 1e-6 : (u == "ms") ? 1e-3 : 1
      printf "%.9g\n", v * f; exit
    }' "$1"
}

echo "== building (release)"
cargo build -q --release --bin landing-gear
bin=target/release/landing-gear

echo "== plant: benches/run_plant.sh"
MEASURE_S=3 benches/run_plant.sh | tee "$tmp/plant.log"

echo "== landings: cargo bench --bench landing"
cargo bench -q --bench landing 2>&1 | tee "$tmp/landing.log" | grep -E "^land|time:" || true

echo "== daemon cycle: cargo bench --bench daemon_cycle"
cargo bench -q --bench daemon_cycle 2>&1 | tee "$tmp/cycle.log" | grep -E "^daemon|^pty|time:" || true

echo "== the Python SDK on the simulator's pty: benches/dxl_sdk_cycle.py"
sdk500="n/a"; sdk0="n/a"
if python3 -c 'import dynamixel_sdk' 2>/dev/null; then
  "$bin" sim --scenario flat --bus-timing --bus-link "$tmp/bus" --telemetry-link "$tmp/tel" \
    --duration 0 >"$tmp/sim.log" 2>&1 &
  sim_pid=$!
  for _ in $(seq 50); do [[ -e "$tmp/bus" ]] && break; sleep 0.1; done
  sdk500=$(python3 benches/dxl_sdk_cycle.py "$tmp/bus" 500 1000 | awk '$1 == "cycles_per_s" { print $2 }')
  sdk0=$(python3 benches/dxl_sdk_cycle.py "$tmp/bus" 0 3000 | awk '$1 == "cycles_per_s" { print $2 }')
  kill "$sim_pid"; wait "$sim_pid" 2>/dev/null || true; sim_pid=""
  echo "dynamixel-sdk: $sdk500 cycles/s at Return Delay 500 us, $sdk0 at 0"
else
  echo "dynamixel-sdk not installed (python3 -m pip install dynamixel-sdk): skipped"
fi

echo "== sweep: 40 landings (slope20 PD, 0-18 deg x seeds 1-4) at 1 and 2 jobs, RK4 and leapfrog"
sweep_rate() { # integrator jobs
  rm -rf "$tmp/sweep"
  "$bin" sweep --scenario slope20 --out "$tmp/sweep" --vary terrain.angle_deg=0:18:2 --seeds 1..4 \
    --jobs "$2" --integrator "$1" 2>&1 | tee -a "$tmp/sweep.log" |
    awk '/landings\/s/ { for (k = 1; k <= NF; k++) if ($k == "landings/s") print $(k - 1) }'
}
sw_r1=$(sweep_rate rk4 1); sw_r2=$(sweep_rate rk4 2)
sw_l1=$(sweep_rate leapfrog 1); sw_l2=$(sweep_rate leapfrog 2)
echo "sweep landings/s: RK4 $sw_r1 (1 job) / $sw_r2 (2 jobs), leapfrog $sw_l1 / $sw_l2"

echo "== latency on ptys: cargo bench --bench cycle_latency"
cargo bench -q --bench cycle_latency 2>&1 | grep -vE "WARN|INFO" | tee "$tmp/latency.log"

steps() { awk -v w="$1" 'index($0, w) == 1 { print $(NF - 2) }' "$tmp/plant.log" | head -1; }
rk4=$(steps "rk4 (reference)"); leap=$(steps "leapfrog"); mj=$(steps "mujoco mj_step")
land_cpu=$(crit "$tmp/landing.log" "land slope20 pd, wire Memory, cpu")
land_leap=$(crit "$tmp/landing.log" "land slope20 pd, wire Memory, leapfrog, cpu")
land_pty=$(crit "$tmp/landing.log" "land slope20 pd, wire Ptys")
cyc() { crit "$tmp/cycle.log" "daemon cycle, bus timing, return delay $1"; }
m500=$(cyc "500 us"); m0=$(cyc "0 us"); p500=$(cyc "500 us, ptys"); p0=$(cyc "0 us, ptys")
u16=$(cyc "500 us, USB latency timer 16 ms"); u1=$(cyc "500 us, USB latency timer 1 ms")
rtt=$(crit "$tmp/cycle.log" "pty round trip, 8 bytes each way (the ptys' floor)")
# Any pty client's ceiling: the wire time, one pty round trip per read, half of one for the
# SYNC_WRITE (it has no reply).
pty_ceiling() { awk -v w="$1" -v r="$rtt" 'BEGIN { if (r == "") print "n/a"; else printf "%.0f", 1 / (w + 8.5 * r) }'; }
share() { awk -v rdt="$1" 'index($0, "return delay " rdt " us, ptys: the simulator") { for (k = 1; k <= NF; k++) if ($k == "cycle") print $(k - 3) }' "$tmp/cycle.log"; }
lat=$(awk '/frame to first SYNC_WRITE/ { print $7, $10 }' "$tmp/latency.log")
jit=$(awk '/cycle-start jitter/ { print $4, $7 }' "$tmp/latency.log")

hz() { awk -v t="$1" 'BEGIN { if (t == "") print "n/a"; else printf "%.0f", 1 / t }'; }
echo
echo "== the table (this machine, this run)"
printf '| what | now | anchor or limit | target |\n|---|---|---|---|\n'
printf '| plant steps/s, slope, 4 contacts (RK4 / leapfrog) | %s / %s | MuJoCo mj_step: %s | 2,000,000 |\n' \
  "${rk4:-n/a}" "${leap:-n/a}" "${mj:-n/a}"
awk -v c="$land_cpu" -v l="$land_leap" -v p="$land_pty" 'BEGIN {
  printf "| one land, slope20 PD, memory (CPU, RK4 / leapfrog) / ptys (wall) | %.1f / %.1f ms / %.0f ms | - | memory: 10 ms (100/s) |\n", c * 1e3, l * 1e3, p * 1e3 }'
printf '| sweep landings/s, 1 / 2 jobs (RK4; leapfrog) | %s / %s; %s / %s | - | 200 on 2 cores |\n' \
  "${sw_r1:-n/a}" "${sw_r2:-n/a}" "${sw_l1:-n/a}" "${sw_l2:-n/a}"
printf '| daemon cycle, RDT 0, memory / ptys | %s / %s Hz | wire: 625 Hz; wire + pty round trips: %s Hz | 500 Hz |\n' "$(hz "$m0")" "$(hz "$p0")" "$(pty_ceiling 0.0016)"
printf '| daemon cycle, RDT 500 us, memory / ptys | %s / %s Hz | wire: 178 Hz; wire + pty round trips: %s Hz | 165 Hz |\n' "$(hz "$m500")" "$(hz "$p500")" "$(pty_ceiling 0.0056)"
awk -v r="$rtt" 'BEGIN { if (r != "") printf "| pty round trip, 8 bytes each way (echo thread, no protocol) | %.1f us | - | - |\n", r * 1e6 }'
printf '| the simulator'"'"'s share of a ptys cycle (bus replies begun late), RDT 500 / 0 | %s / %s us a cycle | - | - |\n' "$(share 500)" "$(share 0)"
printf '| Python dynamixel-sdk on the same pty, RDT 500 / 0 | %s / %s cycles/s | (the peer to beat) | - |\n' "$sdk500" "$sdk0"
printf '| daemon cycle, RDT 500, USB latency timer 16 / 1 ms | %s / %s Hz | - | - |\n' "$(hz "$u16")" "$(hz "$u1")"
printf '| frame to first SYNC_WRITE byte, ptys, p50 / p99 | %s us | - | p99 <= 200 us |\n' "${lat/ / \/ }"
printf '| cycle-start jitter, ptys, p50 / p99 | %s us | - | p99 <= 500 us |\n' "${jit/ / \/ }"
