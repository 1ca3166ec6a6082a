# A single-node Slurm cluster on localhost, for kneeplan's tests and benchmarks (sourced by
# scripts/slurm-cohort-test.sh and scripts/bench-cohort.sh).
#
# slurm_up: installs Debian's slurmctld, slurmd, slurm-client and munge when sbatch is missing
# (needs root and the package registry), then starts munged, slurmctld and slurmd under a
# private state folder $SLURM_DIR with a minimal slurm.conf (node line from `slurmd -C`,
# proctrack/linuxproc, task/none, accounting off) and exports SLURM_CONF. slurm_down stops every
# daemon slurm_up started, by its PID, and removes the folder. slurm_fail prints a reason and
# the daemons' logs, and exits 1; while the cluster is being set up it instead says why it is
# skipped and exits 0, unless KNEEPLAN_REQUIRE_SLURM is set (as .ci/run sets it).

slurm_fail() {
  if [ -n "${SLURM_STARTING:-}" ] && [ -z "${KNEEPLAN_REQUIRE_SLURM:-}" ]; then
    echo "skipped: no local Slurm cluster: $* (set KNEEPLAN_REQUIRE_SLURM to make this an error)" >&2
    exit 0
  fi
  echo "slurm: $*" >&2
  for l in "$SLURM_DIR"/*.log; do [ -f "$l" ] && { echo "== $l" >&2; tail -20 "$l" >&2; }; done
  exit 1
}

slurm_down() {
  [ -n "${SLURM_DIR:-}" ] && [ -d "$SLURM_DIR" ] || return 0
  for f in "$SLURM_DIR"/slurmd.pid "$SLURM_DIR"/slurmctld.pid "$SLURM_DIR"/munged.pid; do
    [ -s "$f" ] && kill "$(cat "$f")" 2>/dev/null || true
  done
  sleep 1
  for f in "$SLURM_DIR"/slurmd.pid "$SLURM_DIR"/slurmctld.pid "$SLURM_DIR"/munged.pid; do
    [ -s "$f" ] && kill -9 "$(cat "$f")" 2>/dev/null || true
  done
  rm -rf "$SLURM_DIR"
}

slurm_up() {
  SLURM_STARTING=1
  if ! command -v sbatch >/dev/null || ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    [ "$(id -u)" = 0 ] || slurm_fail "Slurm is not installed and installing it needs root"
    echo "slurm: installing slurmctld slurmd slurm-client munge"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null || slurm_fail "apt-get update failed"
    apt-get install -y -qq --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null \
      || slurm_fail "installing the Slurm packages failed"
  fi
  SLURM_DIR=$(mktemp -d /tmp/kneeplan-slurm.XXXXXX)
  export SLURM_DIR
  mkdir -p "$SLURM_DIR/state" "$SLURM_DIR/spool"
  head -c 1024 /dev/urandom > "$SLURM_DIR/munge.key"; chmod 400 "$SLURM_DIR/munge.key"
  munged --key-file="$SLURM_DIR/munge.key" --socket="$SLURM_DIR/munge.socket" \
    --pid-file="$SLURM_DIR/munged.pid" --log-file="$SLURM_DIR/munged.log" \
    --seed-file="$SLURM_DIR/munge.seed" -f || slurm_fail "munged did not start"
  local node
  node=$(slurmd -C | head -1)
  [[ "$node" == NodeName=* ]] || slurm_fail "slurmd -C gave no node line: $node"
  # Ports away from Slurm's defaults, so a cluster already on this machine is not disturbed.
  cat > "$SLURM_DIR/slurm.conf" <<CONF
ClusterName=kneeplan-test
SlurmctldHost=$(hostname)
SlurmUser=$(id -un)
SlurmdUser=$(id -un)
AuthType=auth/munge
AuthInfo=socket=$SLURM_DIR/munge.socket
CredType=cred/munge
SlurmctldPort=16817
SlurmdPort=16818
StateSaveLocation=$SLURM_DIR/state
SlurmdSpoolDir=$SLURM_DIR/spool
SlurmctldPidFile=$SLURM_DIR/slurmctld.pid
SlurmdPidFile=$SLURM_DIR/slurmd.pid
SlurmctldLogFile=$SLURM_DIR/slurmctld.log
SlurmdLogFile=$SLURM_DIR/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
ReturnToService=2
$node
PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF
  export SLURM_CONF="$SLURM_DIR/slurm.conf"
  slurmctld || slurm_fail "slurmctld did not start"
  slurmd || slurm_fail "slurmd did not start"
  local _
  for _ in $(seq 30); do
    sinfo -h -o %t 2>/dev/null | grep -q idle && break
    sleep 1
  done
  sinfo -h -o %t | grep -q idle || slurm_fail "the node did not come up: $(sinfo 2>&1)"
  echo "slurm: cluster up ($(sinfo -h -o '%P %D %t %c'))"
  SLURM_STARTING=
}

# slurm_wait JOB: waits until JOB has completed; fails when it or a job it depends on failed.
slurm_wait() {
  local job=$1 state reason _
  for _ in $(seq 3600); do
    state=$(scontrol show job "$job" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -1)
    case "$state" in
      COMPLETED) return 0 ;;
      FAILED|CANCELLED|TIMEOUT|NODE_FAIL|OUT_OF_MEMORY) slurm_fail "job $job ended $state" ;;
      PENDING)
        reason=$(scontrol show job "$job" | sed -n 's/.*Reason=\([A-Za-z_]*\).*/\1/p' | head -1)
        [ "$reason" = DependencyNeverSatisfied ] && slurm_fail "job $job: a job it depends on failed" ;;
    esac
    sleep 1
  done
  slurm_fail "job $job did not finish within an hour"
}
