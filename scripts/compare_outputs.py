#!/usr/bin/env python3
"""Compares two records of scripts/record_outputs.sh: every file of either must be in both and
JSON-identical (numbers bit for bit). Prints the first differing path of each file that
differs; exits 1 if any does. Usage: compare_outputs.py BEFORE_DIR AFTER_DIR.

BEFORE may also be a digest manifest (a record's SHA256SUMS, as kept in scripts/baseline/):
then each of its files must be in AFTER with the same digest (a difference is located by
recording the manifest's commit again and comparing the two directories). Files of AFTER the
manifest does not list are reported, not failed (a manifest may leave out skipped cases).
"""
import hashlib
import json
import os
import sys


def first_difference(a, b, path="$"):
    if type(a) is not type(b):
        return f"{path}: {type(a).__name__} {json.dumps(a)[:80]} vs {type(b).__name__} {json.dumps(b)[:80]}"
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path}.{k}: only in {'after' if k not in a else 'before'}"
            d = first_difference(a[k], b[k], f"{path}.{k}")
            if d:
                return d
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return f"{path}: {len(a)} items vs {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    return None if a == b else f"{path}: {json.dumps(a)[:80]} vs {json.dumps(b)[:80]}"


def files(root):
    out = set()
    for d, _, names in os.walk(root):
        for n in names:
            if n.endswith(".json"):
                out.add(os.path.relpath(os.path.join(d, n), root))
    return out


def against_manifest(manifest, after):
    listed = {}
    for line in open(manifest):
        if line.strip():
            digest, name = line.split(None, 1)
            listed[os.path.normpath(name.strip())] = digest
    present = files(after)
    bad = 0
    for f in sorted(listed):
        if f not in present:
            print(f"MISSING {f}: not in {after}")
            bad += 1
            continue
        digest = hashlib.sha256(open(os.path.join(after, f), "rb").read()).hexdigest()
        if digest != listed[f]:
            print(f"DIFFERS {f}: digest {digest[:12]} instead of {listed[f][:12]}")
            bad += 1
    for f in sorted(present - set(listed)):
        print(f"NEW {f}: not in the manifest")
    print(f"{len(listed)} outputs checked against {manifest}, {bad} differ or are missing")
    sys.exit(1 if bad else 0)


def main():
    before, after = sys.argv[1], sys.argv[2]
    if os.path.isfile(before):
        against_manifest(before, after)
    a, b = files(before), files(after)
    bad = 0
    for f in sorted(a ^ b):
        print(f"MISSING {f}: only in {'before' if f in a else 'after'}")
        bad += 1
    for f in sorted(a & b):
        d = first_difference(json.load(open(os.path.join(before, f))),
                             json.load(open(os.path.join(after, f))))
        if d:
            print(f"DIFFERS {f}: {d}")
            bad += 1
    print(f"{len(a & b)} outputs compared, {bad} differ or are missing")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
