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
cp -r "$DATA/opensim-models/Gait2354_Simbody" "$W/gait"
"$V/bin/python" - "$W" "$KP" <<'PY'
import opensim as o, os, statistics, subprocess, sys, time
w, kp = sys.argv[1:]
o.Logger.setLevelString("error")

def gait_setup():
    """AnalyzeTool + StaticOptimization for Gait2354 walking (reserves and residuals from the
    pipeline's CMC actuator set, 6 Hz coordinate filter), written where the inputs are."""
    os.chdir(f"{w}/gait")
    t = o.AnalyzeTool()
    t.setName("gait2354_walk1")
    t.setModelFilename("subject01_simbody.osim")
    t.setCoordinatesFileName("OutputReference/subject01_walk1_ik.mot")
    t.setExternalLoadsFileName("subject01_walk1_grf.xml")
    t.setLowpassCutoffFrequency(6.0)
    t.setInitialTime(0.4)
    t.setFinalTime(1.6)
    t.setResultsDir("results_SO")
    t.setReplaceForceSet(False)
    files = o.ArrayStr()
    files.append("gait2354_CMC_Actuators.xml")
    t.setForceSetFiles(files)
    so = o.StaticOptimization()
    so.setStartTime(0.4)
    so.setEndTime(1.6)
    so.setActivationExponent(2)
    so.setUseMusclePhysiology(True)
    so.setConvergenceCriterion(1e-4)
    so.setMaxIterations(100)
    t.getAnalysisSet().cloneAndAppend(so)
    t.printToXML("setup_so.xml")
    return f"{w}/gait/setup_so.xml"

def osim_run(setup):
    os.chdir(os.path.dirname(setup))
    t = o.AnalyzeTool(setup); t0 = time.perf_counter(); t.run(); return time.perf_counter() - t0

def kp_run(setup):
    t0 = time.perf_counter()
    subprocess.run([kp, "ms", "so", "--setup", setup, "--out", f"{w}/kp"], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0

for name, setup in [("ankle spring", f"{w}/ankle/staticoptimization_spring_Setup.xml"), ("Gait2354 walking", gait_setup())]:
    os_t = statistics.median(osim_run(setup) for _ in range(3))
    kp_t = statistics.median(kp_run(setup) for _ in range(5))
    print(f"{name} SO: OpenSim {os_t:.3f} s, kneeplan (whole process) {kp_t:.3f} s, ratio {os_t / kp_t:.1f}x")
PY
