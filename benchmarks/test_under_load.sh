#!/usr/bin/env bash
# The suite under load (issue #21): clone HEAD afresh, hold both cores with two busy processes,
# and run `make test` N times in a row (default 3), printing each run's exit code, duration and
# pytest's summary line. A passing suite passes every run: no test may depend on timing or free CPU.
#   bash benchmarks/test_under_load.sh [N]
set -uo pipefail
runs=${1:-3}
repo=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
git clone -q "$repo" "$work/navsuite"
cd "$work/navsuite"
yes > /dev/null & hog1=$!
yes > /dev/null & hog2=$!
trap 'kill $hog1 $hog2 2>/dev/null' EXIT
status=0
for i in $(seq 1 "$runs"); do
  start=$(date +%s)
  make test > "$work/run-$i.log" 2>&1
  rc=$?
  [ $rc -eq 0 ] || status=1
  echo "run $i: exit $rc, $(( $(date +%s) - start )) s, $(grep -E '(passed|failed)' "$work/run-$i.log" | tail -1)"
done
echo "logs in $work"
exit $status
