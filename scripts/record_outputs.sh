#!/usr/bin/env bash
# Records what the examples produce, with the timing fields removed, so that a refactor can show
# its outputs are identical (issue 35): the reachability results of examples/reach/, the
# controller documents of examples/problems/, the kinematic-car and take-over libraries, the
# take-over plan, and the csize and validity columns of `bench synth --only vanderpol`,
# `--only n=2` and `--only n=4`. A command that fails is recorded as its exit code and message.
#
#   scripts/record_outputs.sh OUT_DIR          # everything (about an hour on 2 cores, release)
#   SKIP='tanks?(16|32)' scripts/record_outputs.sh OUT_DIR   # without the n = 16, 32 cases (SHA256SUMS.slow)
#   ONLY='tanks(16|32)' scripts/record_outputs.sh OUT_DIR   # just those
#   scripts/compare_outputs.py BEFORE_DIR AFTER_DIR
#
# BIN names the binary (default target/release/reachsynth, built when missing); TIMEOUT the
# seconds one command may take (default 3600; a timeout is recorded as such).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: scripts/record_outputs.sh OUT_DIR}
bin=${BIN:-target/release/reachsynth}
limit=${TIMEOUT:-3600}
skip=${SKIP:-^$}
only_re=${ONLY:-}
if [ -z "${BIN:-}" ]; then cargo build --release -q; fi
mkdir -p "$out"/{reach,problems,libraries,bench}
norm="python3 scripts/normalize_output.py"

# run NAME OUTFILE CMD…: runs CMD (which writes OUTFILE.raw), then normalizes what it wrote
# into OUTFILE (a controller that fails its checks is written too); a non-zero exit is recorded
# beside it as OUTFILE without .json + .exit.json: {"exit": code or "timeout", "stderr": last line}.
run() {
  local name=$1 file=$2
  shift 2
  if [[ $name =~ $skip ]]; then echo "skip  $name"; return; fi
  if [ -n "$only_re" ] && ! [[ $name =~ $only_re ]]; then return; fi
  local start=$SECONDS code=0
  timeout "$limit" "$@" 2>"$file.err" || code=$?
  if [ -s "$file.raw" ]; then
    $norm "$file.raw" "$file"
  fi
  if [ "$code" -ne 0 ]; then
    python3 - "$code" "$file.err" "${file%.json}.exit.json" <<'PY'
import json, sys
code, err, out = int(sys.argv[1]), sys.argv[2], sys.argv[3]
lines = [l for l in open(err, errors="replace").read().splitlines() if l.strip()]
json.dump({"exit": "timeout" if code == 124 else code, "stderr": lines[-1] if lines else ""},
          open(out, "w"), indent=1, sort_keys=True)
PY
  fi
  rm -f "$file.raw" "$file.err"
  echo "$(printf '%5d' $((SECONDS - start))) s  $name  (exit $code)"
}

for p in examples/reach/*.json; do
  n=$(basename "$p" .json)
  run "reach/$n" "$out/reach/$n.json" "$bin" --quiet reach "$p" --out "$out/reach/$n.json.raw"
done
for p in examples/problems/*.json; do
  n=$(basename "$p" .json)
  run "problems/$n" "$out/problems/$n.json" "$bin" --quiet synth "$p" --out "$out/problems/$n.json.raw"
done
run "libraries/kinematic_car" "$out/libraries/kinematic_car.json" \
  "$bin" --quiet library build examples/libraries/kinematic_car.json \
  --out "$out/libraries/kinematic_car.json.raw"
# The plan reads the library document as written (the record drops its timing members).
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
run "libraries/takeover" "$out/libraries/takeover.json" \
  sh -c "'$bin' --quiet library build examples/automaton/takeover_library.json \
    --out '$tmp/takeover.json' && cp '$tmp/takeover.json' '$out/libraries/takeover.json.raw'"
if [ -f "$tmp/takeover.json" ]; then
  run "plan/takeover" "$out/libraries/takeover_plan.json" \
    "$bin" --quiet plan examples/automaton/takeover_request.json \
    --library "$tmp/takeover.json" --out "$out/libraries/takeover_plan.json.raw"
fi
for only in vanderpol n=2 n=4; do
  run "bench/$only" "$out/bench/$only.json" \
    sh -c "'$bin' --quiet bench synth --only '$only' > '$out/bench/$only.json.raw'"
done

# The digests of the record: small enough to commit (scripts/baseline/), so that a later record
# can be checked against one made on another machine (compare_outputs.py MANIFEST AFTER_DIR).
(cd "$out" && find . -name '*.json' | sort | xargs sha256sum) > "$out/SHA256SUMS"
