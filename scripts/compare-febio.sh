#!/usr/bin/env bash
# Times FEBio 4 beside kneeplan on the febio-peer unconfined block, in one run on one machine
# (`kneeplan fe verify --only block --febio`). Builds FEBio 4.11 (commit 65622b536, the build of
# febio-peer/RESULTS.md: Release, no MKL, so its skyline solver) from its public source into
# $FEBIO_HOME (default ~/.cache/kp-febio) on first use; $FEBIO4 names a FEBio executable to use
# instead. FEBio runs with OMP_NUM_THREADS=2, as RESULTS.md's re-run did.
# usage: scripts/compare-febio.sh [REFDATA]
set -euo pipefail
cd "$(dirname "$0")/.."
export KNEEPLAN_REFDATA="${1:-${KNEEPLAN_REFDATA:-$(pwd)/../shared/data}}"
H="${FEBIO_HOME:-$HOME/.cache/kp-febio}"
FEBIO="${FEBIO4:-$H/src/cbuild/bin/febio4}"
if [ ! -x "$FEBIO" ]; then
  command -v cmake >/dev/null || { echo "cmake is needed to build FEBio (apt-get install cmake)" >&2; exit 2; }
  mkdir -p "$H"
  if [ ! -d "$H/src/.git" ]; then
    git clone -q --filter=blob:limit=5m https://github.com/febiosoftware/FEBio.git "$H/src"
  fi
  git -C "$H/src" checkout -q 65622b536
  mkdir -p "$H/src/cbuild"
  # GCC 12 needs <cstring> where FECore/FSPath.cpp uses strcpy without it, and the link
  # needs OpenMP's runtime.
  (cd "$H/src/cbuild" && cmake .. -DCMAKE_BUILD_TYPE=Release -DSET_DEVCOMMIT=OFF \
    -DCMAKE_CXX_FLAGS="-include cstring" -DCMAKE_EXE_LINKER_FLAGS=-fopenmp \
    -DCMAKE_SHARED_LINKER_FLAGS=-fopenmp >/dev/null && make -j"$(nproc)" febio4 >/dev/null)
fi
cargo build --release -q --bin kneeplan
KP="${CARGO_TARGET_DIR:-$(pwd)/target}/release/kneeplan"
OMP_NUM_THREADS=2 "$KP" fe verify --only block --febio "$FEBIO"
