#!/usr/bin/env bash
# openapi-spec-validator on api/openapi.json, then Schemathesis (PyPI) against a fresh
# `reachsynth serve` with `auth = "tokens"` and an admin token made by `reachsynth token create`
# (so Schemathesis' `ignored_auth` check also sees that requests without it are refused): every
# operation of the served OpenAPI
# document, bounded (EXAMPLES per operation and phase, default 20), all checks: no server
# error, statuses, content types, headers and bodies as documented, malformed requests
# rejected, schema-valid requests accepted. The bodies of POST /v1/jobs and /control and the
# DELETE routes and the library bodies are checked without "positive data acceptance": the
# schema cannot say what makes a problem, a library or a control request valid beyond its types (dimensions that fit the model,
# a state inside the certificate, a job that has ended), so a schema-valid body may rightly be
# 422 or 409; tests/malformed/corpus.json covers those.
#
# Then responses.py makes real data (a primitive, a reach result) and checks one real answer
# of every operation against its documented status, content type and schema.
#
# Usage: tests/schemathesis/run.sh BINARY   (exit status: non-zero if any part failed)
set -euo pipefail
binary=${1:?usage: run.sh path/to/reachsynth}
examples=${EXAMPLES:-20}
venv=${SCHEMATHESIS_VENV:-${TMPDIR:-/tmp}/reachsynth-schemathesis}
if [ ! -x "$venv/bin/schemathesis" ] || [ ! -x "$venv/bin/openapi-spec-validator" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet 'schemathesis>=4,<5' 'openapi-spec-validator>=0.7'
fi
# The committed document is valid OpenAPI 3.1 (a test checks it equals the served one).
"$venv/bin/openapi-spec-validator" "$(dirname "$0")/../../api/openapi.json"
data=$(mktemp -d)
log=$(mktemp)
token=$("$binary" token create --name schemathesis --role admin --data-dir "$data" 2>/dev/null)
export REACHSYNTH_TEST_TOKEN=$token
REACHSYNTH_AUTH=tokens "$binary" serve --listen 127.0.0.1:0 --data-dir "$data" --workers 1 2> "$log" &
server=$!
trap 'kill $server 2>/dev/null || true; wait $server 2>/dev/null || true; rm -rf "$data" "$log"' EXIT
for _ in $(seq 100); do
    addr=$(sed -n 's/^listening on //p' "$log" | head -1)
    [ -n "$addr" ] && break
    sleep 0.1
done
[ -n "$addr" ] || { cat "$log"; exit 1; }
base="http://$addr"
# One worker: schemathesis' threads can trip a CPython 3.11 bug in concurrent AST compilation
# ("AST constructor recursion depth mismatch"), a crash of the tool, not a finding.
common=(--url "$base" --max-examples "$examples" --workers 1 --phases examples,coverage,fuzzing
        --seed 20261220 --no-color --header "Authorization: Bearer $token")
status=0
"$venv/bin/schemathesis" --no-color run "$base/v1/openapi.json" "${common[@]}" --checks all \
    --exclude-method DELETE \
    --exclude-path-regex '^/v1/(jobs|libraries|libraries/import|plan|tokens|(primitives|plans)/\{id\}/control)$' \
    || status=$?
"$venv/bin/schemathesis" --no-color run "$base/v1/openapi.json" "${common[@]}" --checks all \
    --exclude-checks positive_data_acceptance \
    --include-path-regex '^/v1/(jobs|primitives/\{id\}/control|jobs/\{id\}|jobs/\{id\}/result|primitives/\{id\}|libraries|libraries/import|libraries/\{id\}|plan|plans/\{id\}/control|tokens|tokens/\{id\})$' \
    || status=$?
# Real responses with real data: every operation once, bodies validated against the schemas.
"$venv/bin/python" "$(dirname "$0")/responses.py" "$base" || status=$?
exit $status
