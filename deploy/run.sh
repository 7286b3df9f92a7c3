#!/usr/bin/env bash
# Runs a compose file's run to its end and exits with the learner's exit code. The services
# start detached, so that a container that exits (a crashed actor) ends nothing else; the
# learner is waited for; every container's log is kept beside the run's folder
# (deploy/runs/$MAG_RUN.log); then the run is taken down.
#   deploy/run.sh FILE [options of `docker-compose up`, e.g. --scale actor=4]
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: deploy/run.sh FILE [docker-compose up options]" >&2; exit 2; }
file="$1"
shift
compose=(docker-compose -f "$file")
"${compose[@]}" up -d "$@"
learner=$("${compose[@]}" ps -q learner)
[ -n "$learner" ] || { echo "deploy/run.sh: $file started no learner" >&2; exit 1; }
code=$(docker wait "$learner")
mkdir -p "$(dirname "$file")/runs"
"${compose[@]}" logs --no-color >"$(dirname "$file")/runs/${MAG_RUN:-compose}.log" 2>&1 || true
"${compose[@]}" down --timeout 20 >/dev/null 2>&1 || true
echo "deploy/run.sh: the learner exited with $code"
exit "$code"
