"""Real responses of every documented route, checked against the served OpenAPI document.

Schemathesis explores inputs; most ids it invents are unknown, so its success responses are
few. This script makes the data first (a synthesis job and its primitive, a reachability job)
and then calls every operation of /v1/openapi.json with valid inputs, checking each answer's
status is documented for the operation and its body validates against the documented schema
(JSON Schema 2020-12, the document's components resolved). Every call carries the admin token
of REACHSYNTH_TEST_TOKEN (if set) unless it gives its own Authorization header. Usage:
responses.py BASE_URL.
"""
import json
import sys
import time
import urllib.error
import urllib.request

import os

import jsonschema

BASE = sys.argv[1].rstrip("/")
TOKEN = os.environ.get("REACHSYNTH_TEST_TOKEN")


def call(method, path, body=None, headers=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(BASE + path, data=data, method=method)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    headers = dict(headers or {})
    if TOKEN and "Authorization" not in headers:
        headers["Authorization"] = f"Bearer {TOKEN}"
    for k, v in headers.items():
        req.add_header(k, v)
    try:
        with urllib.request.urlopen(req, timeout=120) as r:
            return r.status, r.headers.get("Content-Type", ""), r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers.get("Content-Type", ""), e.read()


def wait(job):
    for _ in range(1200):
        status, _, body = call("GET", f"/v1/jobs/{job}")
        state = json.loads(body)["status"]
        if state in ("succeeded", "failed", "cancelled"):
            return json.loads(body)
        time.sleep(0.1)
    raise SystemExit(f"job {job} did not finish")


spec = json.loads(call("GET", "/v1/openapi.json")[2])
root = sys.path[0] + "/../../examples"
problem = json.load(open(f"{root}/problems/vanderpol_gsc.json"))
reach = json.load(open(f"{root}/reach/vanderpol_lin.json"))
reach["kind"] = "reach"
reach["options"]["time_step"] = 0.1
synth_job = json.loads(call("POST", "/v1/jobs", problem)[2])["id"]
reach_job = json.loads(call("POST", "/v1/jobs", reach)[2])["id"]
primitive = wait(synth_job)["primitive_id"]
wait(reach_job)
later = json.loads(call("POST", "/v1/jobs", problem, {"Idempotency-Key": "responses-1"})[2])["id"]
wait(later)
# A one-member car library with a vehicle (occupancy) and mirror images.
library_spec = json.load(open(f"{root}/libraries/kinematic_car.json"))
library_spec["variations"]["list"] = library_spec["variations"]["list"][1:2]
library_spec["template"]["options"] = {"reach_steps_per_substep": 4}
library = json.loads(call("POST", "/v1/libraries", library_spec)[2])["id"]
for _ in range(1200):
    if json.loads(call("GET", f"/v1/libraries/{library}")[2])["progress"] >= 1:
        break
    time.sleep(0.1)
members = json.loads(call("GET", f"/v1/libraries/{library}")[2])["member_list"]
car = members[0]["primitives"][0]
# A one-step plan over it: the right turn from (8 m/s, heading 0, origin).
plan_request = {"library": library, "start": {"state": [8.0, 0.0, 0.0, 0.0]},
                "goal": {"states": [2], "set": {"type": "interval", "lower": [5.0], "upper": [12.0]}}}
plan = json.loads(call("POST", "/v1/plan", plan_request)[2])["id"]
made = json.loads(call("POST", "/v1/tokens", {"name": "reader", "role": "read", "expires": "1d"})[2])

# (method, path template, filled path, body, headers): every operation, valid inputs.
calls = [
    ("get", "/healthz", "/healthz", None, None),
    ("get", "/metrics", "/metrics", None, None),
    ("post", "/v1/jobs", "/v1/jobs", problem, {"Idempotency-Key": "responses-1"}),
    ("get", "/v1/jobs", "/v1/jobs?limit=2", None, None),
    ("get", "/v1/jobs/{id}", f"/v1/jobs/{synth_job}", None, None),
    ("get", "/v1/jobs/{id}/result", f"/v1/jobs/{reach_job}/result?from=0&to=0.5&dims=1", None, None),
    ("get", "/v1/jobs/{id}/result/plot", f"/v1/jobs/{reach_job}/result/plot?over_time=1&to=0.5", None, None),
    ("get", "/v1/jobs/{id}/result/plot", f"/v1/jobs/{reach_job}/result/plot?from=5&to=6", None, None),
    ("get", "/v1/primitives", "/v1/primitives?contains_state=1.4,2.4&model=vanderpol", None, None),
    ("get", "/v1/primitives/{id}", f"/v1/primitives/{primitive}", None, None),
    ("get", "/v1/primitives/{id}/reachable-sets", f"/v1/primitives/{primitive}/reachable-sets?to=0.2", None, None),
    ("get", "/v1/primitives/{id}/plot", f"/v1/primitives/{primitive}/plot?samples=2", None, None),
    ("get", "/v1/primitives/{id}/plot", f"/v1/primitives/{primitive}/plot?dims=0,9", None, None),
    ("get", "/v1/primitives/{id}/successors", f"/v1/primitives/{primitive}/successors", None, None),
    ("post", "/v1/primitives/{id}/control", f"/v1/primitives/{primitive}/control",
     {"t": 0.1, "x_step": [1.4, 2.4]}, None),
    ("post", "/v1/primitives/{id}/control", f"/v1/primitives/{primitive}/control",
     [{"t": 0.1, "x_step": [1.4, 2.4]}, {"t": 0.1}], None),
    ("post", "/v1/primitives/{id}/control", f"/v1/primitives/{primitive}/control",
     {"t": 0.1, "x_step": [100, 100]}, None),
    ("get", "/v1/jobs/{id}", "/v1/jobs/j-unknown", None, None),
    ("delete", "/v1/jobs/{id}", f"/v1/jobs/{synth_job}", None, None),
    ("delete", "/v1/jobs/{id}/result", f"/v1/jobs/{reach_job}/result", None, None),
    ("delete", "/v1/primitives/{id}", f"/v1/primitives/{primitive}", None, None),
    ("post", "/v1/libraries", "/v1/libraries", library_spec, None),
    ("get", "/v1/libraries", "/v1/libraries?limit=5", None, None),
    ("get", "/v1/libraries/{id}", f"/v1/libraries/{library}?members_limit=2", None, None),
    ("get", "/v1/libraries/{id}/graph", f"/v1/libraries/{library}/graph", None, None),
    ("get", "/v1/libraries/{id}/placements", f"/v1/libraries/{library}/placements?state=10,0.5,20,30", None, None),
    ("get", "/v1/primitives/{id}/occupancy", f"/v1/primitives/{car}/occupancy?from=0&to=0.3&pose=1,2,0.5", None, None),
    ("get", "/v1/primitives/{id}/occupancy", f"/v1/primitives/{car}/occupancy?mirror=true", None, None),
    ("get", "/v1/primitives/{id}/successors", f"/v1/primitives/{car}/successors", None, None),
    ("post", "/v1/libraries/import", "/v1/libraries/import", {"format": "reachsynth-library", "version": 1}, None),
    ("post", "/v1/plan", "/v1/plan", plan_request, None),
    ("get", "/v1/plans/{id}", f"/v1/plans/{plan}", None, None),
    ("get", "/v1/plans/{id}/plot", f"/v1/plans/{plan}/plot?time=1", None, None),
    ("post", "/v1/plans/{id}/control", f"/v1/plans/{plan}/control", {"t": 0.1, "x_step": [8.0, 0.0, 0.0, 0.0]}, None),
    ("post", "/v1/plans/{id}/control", f"/v1/plans/{plan}/control", [{"t": 0.1, "x_step": [8.0, 0.0, 0.0, 0.0]}, {"t": 9.0, "x_step": [8.0, 0.0, 0.0, 0.0]}], None),
    ("post", "/v1/plans/{id}/control", f"/v1/plans/{plan}/control", {"t": 0.1, "x_step": [8.0, 0.0, 0.0, 3.0]}, None),
    ("get", "/v1/whoami", "/v1/whoami", None, None),
    ("get", "/v1/whoami", "/v1/whoami", None, {"Authorization": f"Bearer {made['token']}"}),
    ("get", "/v1/jobs", "/v1/jobs", None, {"Authorization": "Bearer rsk_not_a_token"}),
    ("post", "/v1/jobs", "/v1/jobs", problem, {"Authorization": f"Bearer {made['token']}"}),
    ("get", "/v1/tokens", "/v1/tokens", None, None),
    ("post", "/v1/tokens", "/v1/tokens", {"name": "submitter", "role": "submit", "max_queued_jobs": 5}, None),
    ("post", "/v1/tokens", "/v1/tokens", {"name": "bad name", "role": "read"}, None),
    ("delete", "/v1/tokens/{id}", f"/v1/tokens/{made['id']}", None, None),
    ("delete", "/v1/tokens/{id}", "/v1/tokens/0000000000000000", None, None),
    ("delete", "/v1/libraries/{id}", f"/v1/libraries/{library}", None, None),
    ("delete", "/v1/jobs/{id}", f"/v1/jobs/{later}?purge=true", None, None),
]
covered = set()
failures = []
# The documented example body is a job the service accepts (what Swagger UI sends).
body = spec["paths"]["/v1/jobs"]["post"]["requestBody"]["content"]["application/json"].get("example")
status, _, raw = call("POST", "/v1/jobs", body)
if status != 202:
    failures.append(f"the documented POST /v1/jobs example gets {status}: {raw[:200]}")
for method, template, path, body, headers in calls:
    status, content_type, raw = call(method.upper(), path, body, headers)
    op = spec["paths"][template][method]
    covered.add((template, method))
    documented = op["responses"].get(str(status))
    if documented is None:
        failures.append(f"{method} {path}: status {status} is not documented")
        continue
    content = documented.get("content", {})
    media = content_type.split(";")[0].strip()
    if media not in content:
        failures.append(f"{method} {path}: content type {media} not documented for {status}")
        continue
    schema = content[media].get("schema")
    if media != "application/json" or schema is None:
        continue
    root_schema = dict(schema, components=spec["components"])
    try:
        jsonschema.validate(json.loads(raw), root_schema, cls=jsonschema.Draft202012Validator)
    except jsonschema.ValidationError as e:
        failures.append(f"{method} {path} ({status}): {e.message} at {list(e.absolute_path)}")
operations = {(p, m) for p, item in spec["paths"].items() for m in item if m in ("get", "post", "delete", "put", "patch")}
missing = operations - covered
if missing:
    failures.append(f"operations not called: {sorted(missing)}")
print(f"{len(calls)} responses of {len(operations)} operations checked against the OpenAPI document")
for f in failures:
    print("FAIL", f)
sys.exit(1 if failures else 0)
