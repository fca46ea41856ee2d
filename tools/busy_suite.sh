#!/usr/bin/env bash
# `make test-busy [RUNS=5]`: the whole suite on a fresh clone of this checkout's HEAD, under the
# load a developer's machine always has: one core kept busy by a spinning process at normal
# priority, and a `fluidfish evolve` running on a ROS domain of its own (211) meanwhile. RUNS
# suites in a row (`make test` each, fresh clone once); stops at the first red one and says
# which. Each suite's log: BUSY_DIR/suite-K.log (default BUSY_DIR: a new folder under /tmp).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
RUNS="${RUNS:-5}"
DIR="${BUSY_DIR:-$(mktemp -d /tmp/fluidfish-busy-XXXXXX)}"
mkdir -p "$DIR"
# The clone's own environment, not this checkout's (make exports VENV and AMENT_PREFIX_PATH).
unset VENV AMENT_PREFIX_PATH MAKEFLAGS MAKELEVEL MFLAGS
git clone -q "$ROOT" "$DIR/clone"
cd "$DIR/clone"
make setup > "$DIR/setup.log" 2>&1 || { tail -n 20 "$DIR/setup.log"; exit 1; }
pids=()
cleanup() { for p in "${pids[@]}"; do kill -- -"$p" 2>/dev/null || kill "$p" 2>/dev/null || true; done; }
trap cleanup EXIT
setsid python3 -c 'while True: pass' & pids+=($!)
# In sessions of their own (setsid), so that the exit takes their whole process groups along.
ROS_DOMAIN_ID=211 DIR="$DIR" setsid bash -c 'k=0; while :; do k=$((k + 1))
    .venv/bin/fluidfish evolve --generations 100000 --population 10 --out "$DIR/load-$k" \
      > "$DIR/load.log" 2>&1 || sleep 1
  done' & pids+=($!)
echo "test-busy: $RUNS suites of $(git log --oneline -1) in $DIR/clone, under a spinning core and an evolve on domain 211"
for k in $(seq 1 "$RUNS"); do
  start=$(date +%s)
  if make test > "$DIR/suite-$k.log" 2>&1; then
    echo "test-busy: suite $k of $RUNS green in $(( $(date +%s) - start )) s: $(grep -E '[0-9]+ passed' "$DIR/suite-$k.log" | tail -n 1)"
  else
    echo "test-busy: suite $k of $RUNS RED after $(( $(date +%s) - start )) s; its log: $DIR/suite-$k.log" >&2
    grep -E '^(FAILED|ERROR) ' "$DIR/suite-$k.log" >&2 || tail -n 20 "$DIR/suite-$k.log" >&2
    exit 1
  fi
done
echo "test-busy: all $RUNS suites green"
