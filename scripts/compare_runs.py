#!/usr/bin/env python3
"""Compares two kdem output trees file by file, to the bit.

    python3 scripts/compare_runs.py REFERENCE_DIR OTHER_DIR [--report FILE]

Every file under REFERENCE_DIR must exist under OTHER_DIR and hold the same
values:
  - *.h5: the same groups, every dataset with the same shape, type and bytes,
    and the same attributes, except those that say where and how a run ran
    (RUN_FIELDS below);
  - *.json: the same keys and values, except RUN_FIELDS and timing;
  - everything else (dumps, LAMMPS data files, csv, md): the same bytes.
Where a numeric dataset or dump differs, the largest absolute and relative
difference are printed, so a mismatch says how far apart the runs are. Exit 0
when everything is the same, 1 otherwise, 2 on bad arguments. Needs h5py and
numpy (Debian python3-h5py).
"""

import argparse
import json
import os
import sys

import h5py
import numpy as np

# Fields that name the machine, the build and the timing, not the physics: these
# names (run_h5, settled_h5: a study record's stamp of when a file was written;
# calibration, machine: a plan's measurement of this machine), and every name
# with "seconds" in it or ending in "per_second" or starting with "memory".
RUN_FIELDS = {"backend", "device", "architecture", "threads", "execution", "wall", "run_h5", "settled_h5",
              "calibration", "machine"}


def run_field(key):
    return key in RUN_FIELDS or "seconds" in key or key.endswith("per_second") or key.startswith("memory")


def numeric_gap(a, b):
    """Largest absolute and relative difference of two equal-shaped numeric arrays."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    both = np.isfinite(a) & np.isfinite(b)
    if not both.any():
        return 0.0, 0.0
    d = np.abs(a[both] - b[both])
    scale = np.maximum(np.abs(a[both]), np.abs(b[both]))
    rel = np.where(scale > 0, d / np.where(scale > 0, scale, 1), 0)
    return float(d.max()), float(rel.max())


def same_array(a, b):
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def compare_h5(ref, other, problems):
    with h5py.File(ref, "r") as fa, h5py.File(other, "r") as fb:
        names_a, names_b = [], []
        fa.visit(names_a.append)
        fb.visit(names_b.append)
        for n in sorted(set(names_a) ^ set(names_b)):
            problems.append("%s: /%s only in %s" % (ref, n, "the reference" if n in names_a else "the other"))
        for n in ["/"] + sorted(set(names_a) & set(names_b)):
            oa, ob = fa[n], fb[n]
            compare_attrs(ref, n, oa.attrs, ob.attrs, problems)
            if isinstance(oa, h5py.Dataset):
                va, vb = oa[()], ob[()]
                va, vb = np.asarray(va), np.asarray(vb)
                if not same_array(va, vb):
                    gap = ""
                    if va.shape == vb.shape and va.dtype.kind in "fiu" and vb.dtype.kind in "fiu":
                        gap = " (largest difference %.3g absolute, %.3g relative)" % numeric_gap(va, vb)
                    problems.append("%s: dataset %s differs%s" % (ref, n, gap))


def compare_attrs(path, obj, aa, ab, problems):
    for k in sorted(k for k in set(aa.keys()) | set(ab.keys()) if not run_field(k)):
        if k not in aa or k not in ab:
            problems.append("%s: attribute %s of %s in one file only" % (path, k, obj))
            continue
        va, vb = np.asarray(aa[k]), np.asarray(ab[k])
        if not same_array(va, vb):
            problems.append("%s: attribute %s of %s differs: %r vs %r" % (path, k, obj, aa[k], ab[k]))


def strip_run_fields(value):
    if isinstance(value, dict):
        return {k: strip_run_fields(v) for k, v in value.items() if not run_field(k)}
    if isinstance(value, list):
        return [strip_run_fields(v) for v in value]
    return value


def compare_json(ref, other, problems):
    with open(ref) as f:
        a = strip_run_fields(json.load(f))
    with open(other) as f:
        b = strip_run_fields(json.load(f))
    if a != b:
        keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k)) if isinstance(a, dict) else ["(root)"]
        problems.append("%s: differs in %s" % (ref, ", ".join(keys[:12])))


def dump_gap(ref, other):
    """For text files of numbers (dumps, data files): the largest numeric gap."""
    worst_abs = worst_rel = 0.0
    with open(ref) as fa, open(other) as fb:
        for la, lb in zip(fa, fb):
            if la == lb:
                continue
            ta, tb = la.split(), lb.split()
            if len(ta) != len(tb):
                return None
            try:
                a = np.array([float(t) for t in ta])
                b = np.array([float(t) for t in tb])
            except ValueError:
                return None
            ab, rl = numeric_gap(a, b)
            worst_abs, worst_rel = max(worst_abs, ab), max(worst_rel, rl)
    return worst_abs, worst_rel


def compare_bytes(ref, other, problems):
    with open(ref, "rb") as fa, open(other, "rb") as fb:
        if fa.read() == fb.read():
            return
    gap = dump_gap(ref, other)
    detail = " (largest numeric difference %.3g absolute, %.3g relative)" % gap if gap else ""
    problems.append("%s: bytes differ%s" % (ref, detail))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("reference")
    ap.add_argument("other")
    ap.add_argument("--report", help="also write the result to this file")
    args = ap.parse_args()
    for d in (args.reference, args.other):
        if not os.path.isdir(d):
            print("compare_runs: %s is not a folder" % d, file=sys.stderr)
            return 2
    problems, files = [], 0
    for top, _, names in os.walk(args.reference):
        for name in sorted(names):
            ref = os.path.join(top, name)
            rel = os.path.relpath(ref, args.reference)
            if name.endswith(".log") or name.endswith(".tmp") or name.endswith(".lock"):
                continue  # logs carry timings, a study's lock its holder's process
            other = os.path.join(args.other, rel)
            files += 1
            if not os.path.exists(other):
                problems.append("%s: missing in %s" % (rel, args.other))
            elif name.endswith(".h5"):
                compare_h5(ref, other, problems)
            elif name.endswith(".json"):
                compare_json(ref, other, problems)
            else:
                compare_bytes(ref, other, problems)
    lines = ["compare_runs: %d files of %s against %s" % (files, args.other, args.reference)]
    lines += ["  " + p for p in problems]
    lines.append("compare_runs: %s" % ("all the same" if not problems else "%d differences" % len(problems)))
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    if args.report:
        with open(args.report, "w") as f:
            f.write(text)
    return 0 if not problems and files > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
