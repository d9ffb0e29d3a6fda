#!/usr/bin/env bash
# beside_load.sh RUNS CMD...: run CMD RUNS times in a row beside two busy processes (one per core
# of a 2-core machine), stopping at the first failure; the busy processes end with the script.
set -u
runs=$1
shift
busy=()
for _ in 1 2; do
  bash -c 'while :; do :; done' &
  busy+=("$!")
done
trap 'kill "${busy[@]}" 2>/dev/null; wait 2>/dev/null' EXIT
for run in $(seq 1 "$runs"); do
  echo "beside_load: run $run of $runs beside ${#busy[@]} busy processes (pids ${busy[*]})"
  "$@" || { rc=$?; echo "beside_load: run $run failed (exit $rc)"; exit "$rc"; }
done
echo "beside_load: $runs of $runs runs passed"
