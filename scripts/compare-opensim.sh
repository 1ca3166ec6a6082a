#!/usr/bin/env bash
# Times OpenSim 4.x beside kneeplan, in one run on one machine, and prints the ratios:
# static optimisation of the ankle-spring trial and of Gait2354 walking, and Gait2354
# subject01's ScaleTool and InverseKinematicsTool (with their accuracy against OpenSim's
# results of the same run). Installs OpenSim from PyPI into a virtual environment
# ($OSIM_VENV, default ~/.cache/kp-osim-venv) on first use. $REPS sets the repetitions
# (default: OpenSim 3, kneeplan 5); times are medians.
# usage: scripts/compare-opensim.sh [REFDATA]
set -euo pipefail
cd "$(dirname "$0")/.."
DATA="${1:-${KNEEPLAN_REFDATA:-$(pwd)/../shared/data}}"
V="${OSIM_VENV:-$HOME/.cache/kp-osim-venv}"
if ! "$V/bin/python" -c 'import opensim' 2>/dev/null; then
  python3 -m venv "$V" && "$V/bin/pip" -q install opensim
fi
cargo build --release -q --bin kneeplan
KP="${CARGO_TARGET_DIR:-$(pwd)/target}/release/kneeplan"
W="$(mktemp -d)"; trap 'rm -rf "$W"' EXIT
cp -r "$DATA/opensim-core/so_ankle_spring" "$W/ankle"
cp -r "$DATA/opensim-models/Gait2354_Simbody" "$W/gait"
# Scale in its own copy: the ScaleTool writes its models beside its setup.
cp -r "$DATA/opensim-models/Gait2354_Simbody" "$W/scale"
# IK on the model OpenSim 4.6's ScaleTool made (the name the IK setup gives), the same
# input for both tools whatever the Scale runs above produce.
cp -r "$DATA/opensim-models/Gait2354_Simbody" "$W/ik"
cp "$DATA/opensim-generated/gait2354_subject01_scale_ik/subject01_simbody_markers_placed.osim" \
  "$W/ik/subject01_simbody.osim"
"$V/bin/python" - "$W" "$KP" <<'PY'
import contextlib, ctypes, math, opensim as o, os, re, statistics, subprocess, sys, time
w, kp = sys.argv[1:]
o.Logger.setLevelString("error")

@contextlib.contextmanager
def quiet():
    """Silences what OpenSim's C++ prints on stdout (the tools' model summaries)."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush(); libc.fflush(None)
    saved, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    try:
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, 1); os.close(saved); os.close(null)
REPS = os.environ.get("REPS")
OS_REPS, KP_REPS = (int(REPS), int(REPS)) if REPS else (3, 5)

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

def kp_run(*args):
    t0 = time.perf_counter()
    subprocess.run([kp, "ms", *args], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0

def interleaved(os_run, kp_run_):
    """Medians of OpenSim's and kneeplan's times, their repetitions alternating so that a
    change in the machine's load falls on both."""
    os_ts, kp_ts = [], []
    for r in range(max(OS_REPS, KP_REPS)):
        if r < OS_REPS:
            os_ts.append(os_run())
        if r < KP_REPS:
            kp_ts.append(kp_run_())
    return statistics.median(os_ts), statistics.median(kp_ts)

def report(name, os_t, kp_t, what="tool.run()"):
    print(f"{name}: OpenSim {os_t:.3f} s ({what}), kneeplan (whole process) {kp_t:.3f} s, "
          f"ratio {os_t / kp_t:.1f}x")

for name, setup in [("ankle spring", f"{w}/ankle/staticoptimization_spring_Setup.xml"), ("Gait2354 walking", gait_setup())]:
    os_t = statistics.median(osim_run(setup) for _ in range(OS_REPS))
    kp_t = statistics.median(kp_run("so", "--setup", setup, "--out", f"{w}/kp") for _ in range(KP_REPS))
    report(f"{name} SO", os_t, kp_t)

def read_mot(path):
    """(labels, columns) of an OpenSim storage file, the time column first."""
    with open(path) as f:
        lines = f.read().splitlines()
    at = next(k for k, l in enumerate(lines) if l.strip().lower() == "endheader")
    labels = lines[at + 1].split("\t")
    rows = [[float(x) for x in l.split()] for l in lines[at + 2:] if l.strip()]
    return [s.strip() for s in labels], [list(c) for c in zip(*rows)]

def rmse_per_column(ours, theirs):
    """{label: (RMSE, max |difference|)} over the rows of equal time (both tools solve the
    trial's frames)."""
    (la, ca), (lb, cb) = read_mot(ours), read_mot(theirs)
    rows = [(i, j) for i, t in enumerate(ca[0]) for j, s in enumerate(cb[0]) if abs(t - s) < 1e-6]
    assert rows, f"{ours} and {theirs} share no frame"
    out = {}
    for k, label in enumerate(lb[1:], 1):
        if label not in la:
            continue
        i = la.index(label)
        d = [ca[i][r] - cb[k][s] for r, s in rows]
        out[label] = (math.sqrt(sum(x * x for x in d) / len(d)), max(abs(x) for x in d))
    return out, len(rows)

def print_accuracy(diff, n, what):
    rot = {k: v for k, v in diff.items() if not re.match(r"pelvis_t[xyz]$", k)}
    tra = {k: v for k, v in diff.items() if k not in rot}
    worst = max(rot, key=lambda k: rot[k][0])
    print(f"  {what}, {n} frames: RMSE per coordinate (kneeplan against OpenSim):")
    print("   " + ", ".join(f"{k} {v[0]:.4f}" for k, v in rot.items()) + " (deg)")
    if tra:
        print("   " + ", ".join(f"{k} {1e3 * v[0]:.4f}" for k, v in tra.items()) + " (mm)")
    print(f"   worst {worst}: RMSE {rot[worst][0]:.4f} deg, max {max(v[1] for v in rot.values()):.4f} deg"
          + (f"; translations max {1e3 * max(v[1] for v in tra.values()):.4f} mm" if tra else ""))

def mean_marker_rms(errors):
    labels, cols = read_mot(errors)
    c = cols[labels.index("marker_error_RMS")]
    return sum(c) / len(c)

# Inverse kinematics of walk1, 0.4-1.6 s, the setup's tasks, on the same marker-placed model.
ik_setup = f"{w}/ik/subject01_Setup_IK.xml"
def osim_ik():
    os.chdir(f"{w}/ik")
    with quiet():
        t0 = time.perf_counter()
        ik = o.InverseKinematicsTool(ik_setup)
        ik.setOutputMotionFileName(f"{w}/ik/osim_walk1_ik.mot")
        ik.setResultsDir(f"{w}/ik/osim")
        assert ik.run()
        return time.perf_counter() - t0
os_t, kp_t = interleaved(osim_ik, lambda: kp_run("ik", "--setup", ik_setup, "--out", f"{w}/kp_ik"))
report("Gait2354 subject01 walk1 IK (73 frames)", os_t, kp_t, "InverseKinematicsTool(setup).run()")
diff, n = rmse_per_column(f"{w}/kp_ik/subject01_walk1_ik.mot", f"{w}/ik/osim_walk1_ik.mot")
print_accuracy(diff, n, "IK")
print(f"  marker RMS, mean over frames: OpenSim {1e3 * mean_marker_rms(f'{w}/ik/osim/subject01_ik_marker_errors.sto'):.3f} mm, "
      f"kneeplan {1e3 * mean_marker_rms(f'{w}/kp_ik/subject01_ik_marker_errors.sto'):.3f} mm")

# ScaleTool: measurements, manual scales, masses, marker placement.
scale_setup = f"{w}/scale/subject01_Setup_Scale.xml"
def osim_scale():
    os.chdir(f"{w}/scale")
    with quiet():
        t0 = time.perf_counter()
        assert o.ScaleTool(scale_setup).run()
        return time.perf_counter() - t0
os_t, kp_t = interleaved(osim_scale, lambda: kp_run("scale", "--setup", scale_setup, "--out", f"{w}/kp_scale"))
report("Gait2354 subject01 Scale", os_t, kp_t, "ScaleTool(setup).run()")

def scale_set(path):
    text = open(path).read()
    return {m.group(2).strip(): [float(x) for x in m.group(1).split()]
            for m in re.finditer(r"<scales>([^<]*)</scales>\s*<segment>([^<]*)</segment>", text)}
ours, theirs = scale_set(f"{w}/kp_scale/subject01_scaleSet_applied.xml"), scale_set(f"{w}/scale/subject01_scaleSet_applied.xml")
common = sorted(set(ours) & set(theirs))
rel = max(abs(a - b) / abs(b) for k in common for a, b in zip(ours[k], theirs[k]))
print(f"  scale factors: {len(common)} bodies in both scale sets ({len(theirs)} OpenSim's), "
      f"largest relative difference {rel:.2e} (OpenSim writes 6 significant digits)")

def markers(path):
    with quiet():
        m = o.Model(path)
    ms = m.getMarkerSet()
    return {ms.get(i).getName(): [ms.get(i).get_location().get(k) for k in range(3)] for i in range(ms.getSize())}
mo, mk = markers(f"{w}/scale/subject01_simbody.osim"), markers(f"{w}/kp_scale/subject01_simbody.osim")
gap = {k: math.dist(mo[k], mk[k]) for k in mo if k in mk}
worst = max(gap, key=gap.get)
print(f"  placed markers: {len(gap)} compared, mean distance {1e3 * sum(gap.values()) / len(gap):.3f} mm, "
      f"largest {1e3 * gap[worst]:.3f} mm ({worst})")
# OpenSim writes the static pose as states (radians, /jointset/<joint>/<coordinate>/value),
# kneeplan as coordinates (degrees).
lo, co = read_mot(f"{w}/scale/subject01_static_output.mot")
lk, ck = read_mot(f"{w}/kp_scale/subject01_static_output.mot")
pose = {}
for k, label in enumerate(lo):
    name = label.split("/")[-2] if label.endswith("/value") else None
    if name in lk:
        translation = re.match(r"pelvis_t[xyz]$", name) is not None
        theirs = co[k][0] if translation else math.degrees(co[k][0])
        pose[name] = (abs(ck[lk.index(name)][0] - theirs) * (1e3 if translation else 1), "mm" if translation else "deg")
worst = max(pose, key=lambda k: pose[k][0] if pose[k][1] == "deg" else 0)
worst_t = max(pose, key=lambda k: pose[k][0] if pose[k][1] == "mm" else 0)
print(f"  static pose ({len(pose)} coordinates): largest difference {worst} {pose[worst][0]:.4f} deg, "
      f"{worst_t} {pose[worst_t][0]:.4f} mm")
PY
