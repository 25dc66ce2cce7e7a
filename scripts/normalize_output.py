#!/usr/bin/env python3
"""Writes a command's output without its timing, for comparisons across builds (issue 35).

JSON (reachability results, controller documents, library documents, plans): every member whose
name contains `seconds` or `elapsed` is removed at any depth; keys are sorted; numbers keep their
exact values (Python reads and writes doubles with shortest round-trip text). A markdown table
(`bench synth`): its rows as objects of the columns that are not times (headers containing
`seconds` or `speed`). Usage: normalize_output.py IN OUT.
"""
import json
import sys

TIMING = ("seconds", "elapsed")


def strip(v):
    if isinstance(v, dict):
        return {k: strip(x) for k, x in v.items() if not any(t in k for t in TIMING)}
    if isinstance(v, list):
        return [strip(x) for x in v]
    return v


def table(text):
    rows = [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in text.splitlines()
        if line.strip().startswith("|")
    ]
    if not rows:
        raise SystemExit("neither JSON nor a markdown table")
    head, body = rows[0], [r for r in rows[1:] if not set("".join(r)) <= set("-: ")]
    keep = [i for i, h in enumerate(head) if not any(t in h for t in ("seconds", "speed"))]
    return [{head[i]: r[i] for i in keep if i < len(r)} for r in body]


def main():
    src, dst = sys.argv[1], sys.argv[2]
    text = open(src).read()
    try:
        value = strip(json.loads(text))
    except json.JSONDecodeError:
        value = table(text)
    with open(dst, "w") as f:
        json.dump(value, f, indent=1, sort_keys=True)
        f.write("\n")


if __name__ == "__main__":
    main()
