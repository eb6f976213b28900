#!/usr/bin/env python3
"""Contacts per sphere of a LAMMPS data file (atom_style sphere), as kdem's step sees them.

Prints, per sphere: the pairs in the half neighbour list (centre distance within
Ri + Rj + skin, frozen-frozen pairs excluded), the pairs in contact (within
Ri + Rj), and the wall contacts against lo/hi plane pairs. These are the counts
that the per-contact costs of docs/performance.md multiply. Needs numpy and
scipy (Debian's /usr/bin/python3 has both).

  /usr/bin/python3 bench/contact_counts.py build-bench/hopper/prep-N10000-*/start.data \\
      --frozen-type 2 --skin 0.2 --wall x 0 48 --wall z 0 1.2
"""
import argparse
import sys

import numpy as np
from scipy.spatial import cKDTree


def read_atoms(path):
    lines = open(path).read().split("\n")
    start = next(i for i, l in enumerate(lines) if l.strip().startswith("Atoms"))
    rows = []
    for line in lines[start + 2:]:
        if not line.strip():
            break
        rows.append([float(t) for t in line.split()[:7]])
    return np.array(rows)  # id type diameter density x y z


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data")
    ap.add_argument("--frozen-type", type=int, action="append", default=[])
    ap.add_argument("--skin", type=float, default=0.2)
    ap.add_argument("--wall", nargs=3, action="append", default=[], metavar=("AXIS", "LO", "HI"))
    a = ap.parse_args()
    atoms = read_atoms(a.data)
    n = len(atoms)
    radius = 0.5 * atoms[:, 2]
    x = atoms[:, 4:7]
    frozen = np.isin(atoms[:, 1].astype(int), a.frozen_type)
    tree = cKDTree(x)
    reach = 2 * radius.max() + a.skin
    pairs = tree.query_pairs(reach, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    dist = np.linalg.norm(x[i] - x[j], axis=1)
    keep = ~(frozen[i] & frozen[j])
    listed = keep & (dist <= radius[i] + radius[j] + a.skin)
    touching = keep & (dist < radius[i] + radius[j])
    walls = 0
    for axis, lo, hi in a.wall:
        c = x[:, "xyz".index(axis)]
        d = np.minimum(c - float(lo), float(hi) - c)
        walls += int(np.sum((d * d <= radius * radius) & ~frozen))
    print("%s: %d spheres (%d frozen)" % (a.data, n, int(frozen.sum())))
    print("per sphere: listed pairs %.3f, touching pairs %.3f, wall contacts %.3f"
          % (listed.sum() / n, touching.sum() / n, walls / n))


if __name__ == "__main__":
    sys.exit(main())
