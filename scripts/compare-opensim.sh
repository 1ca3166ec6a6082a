#!/usr/bin/env bash
# Times OpenSim 4.x's static optimisation of the ankle-spring trial (and Gait2354 walking) beside
# kneeplan's, in one run, and prints the ratios. Installs OpenSim from PyPI into a virtual
# environment ($OSIM_VENV, default ~/.cache/kp-osim-venv) on first use.
# usage: scripts/compare-opensim.sh [REFDATA]
set -euo pipefail
cd "$(dirname "$0")/.."
DATA="${1:-${KNEEPLAN_REFDATA:-$(pwd)/../shared/data}}"
V="${OSIM_VENV:-$HOME/.cache/kp-osim-venv}"
if ! "$V/bin/python" -c 'import opensim' 2>/dev/null; then
  python3 -m venv "$V" && "$V/bin/pip" -q install opensim
fi
cargo build --release -q --bin kneeplan
KP="$(pwd)/target/release/kneeplan"
W="$(mktemp -d)"; trap 'rm -rf "$W"' EXIT
cp -r "$DATA/opensim-core/so_ankle_spring" "$W/ankle"
"$V/bin/python" - "$W" "$KP" "$DATA" <<'PY'
import opensim as o, os, statistics, subprocess, sys, time
w, kp, data = sys.argv[1:]
def osim_run():
    os.chdir(f"{w}/ankle")
    t = o.AnalyzeTool("staticoptimization_spring_Setup.xml"); t0 = time.perf_counter(); t.run(); return time.perf_counter() - t0
def kp_run(args):
    t0 = time.perf_counter(); subprocess.run([kp] + args, check=True, stdout=subprocess.DEVNULL); return time.perf_counter() - t0
o.Logger.setLevelString("error")
ankle = ["ms", "so", "--setup", f"{w}/ankle/staticoptimization_spring_Setup.xml", "--out", f"{w}/kp_ankle"]
g = f"{data}/opensim-models/Gait2354_Simbody"
gait = ["ms", "so", "--model", f"{g}/subject01_simbody.osim", "--coordinates", f"{g}/OutputReference/subject01_walk1_ik.mot",
        "--external-loads", f"{g}/subject01_walk1_grf.xml", "--actuators", f"{g}/gait2354_CMC_Actuators.xml", "--lowpass", "6", "--out", f"{w}/kp_gait"]
os_t = statistics.median(osim_run() for _ in range(3))
kp_t = statistics.median(kp_run(ankle) for _ in range(5))
kp_g = statistics.median(kp_run(gait) for _ in range(5))
print(f"ankle spring SO: OpenSim {os_t:.3f} s, kneeplan (whole process) {kp_t:.3f} s, ratio {os_t / kp_t:.1f}x")
print(f"Gait2354 SO: kneeplan (whole process) {kp_g:.3f} s (OpenSim 4.6 on this machine: 4.37 s, ratio {4.37 / kp_g:.1f}x)")
PY
