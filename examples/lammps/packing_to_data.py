"""Writes a conbal packing CSV (packing-final.csv of a run: three rows of the cell matrix H, whose
columns are the cell vectors, then x,y,z,radius in m) as a LAMMPS data file (atom_style sphere,
glass beads of 2500 kg/m3), for the comparison in docs/performance.md.

A cell that is not orthogonal (a servo-controlled compaction leaves shear strains of some 0.1 %)
is written as LAMMPS's triclinic box: the cell vectors turned so that the first lies along x and
the second in the x-y plane (tilt factors xy, xz, yz), every sphere at the same fractional
coordinates. The packing is the same up to that rotation.

    python3 packing_to_data.py RUN/packing-final.csv pack.data
"""
import math
import sys


def dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def solve(h, x):
    """Fractional coordinates s with H s = x (Cramer's rule; H's columns are the cell vectors)."""
    c = [[h[r][k] for r in range(3)] for k in range(3)]
    det = dot(c[0], cross(c[1], c[2]))
    return [
        dot(x, cross(c[1], c[2])) / det,
        dot(c[0], cross(x, c[2])) / det,
        dot(c[0], cross(c[1], x)) / det,
    ]


src, dst = sys.argv[1], sys.argv[2]
rows = [l for l in open(src).read().splitlines() if l and not l.startswith("#")]
h = [[float(v) for v in r.split(",")] for r in rows[:3]]
a, b, c = ([h[r][k] for r in range(3)] for k in range(3))
if dot(a, cross(b, c)) <= 0:
    sys.exit("packing_to_data.py: the cell vectors are not right-handed")
# LAMMPS's restricted triclinic form of the same cell (its documentation, "Triclinic boxes").
lx = math.sqrt(dot(a, a))
ahat = [v / lx for v in a]
xy = dot(b, ahat)
ly = math.sqrt(dot(cross(ahat, b), cross(ahat, b)))
xz = dot(c, ahat)
yz = (dot(b, c) - xy * xz) / ly
lz = math.sqrt(dot(c, c) - xz * xz - yz * yz)
tri = [[lx, xy, xz], [0.0, ly, yz], [0.0, 0.0, lz]]
spheres = [[float(v) for v in r.split(",")] for r in rows[3:]]
with open(dst, "w") as f:
    f.write(f"conbal packing {src}\n\n{len(spheres)} atoms\n1 atom types\n\n")
    for name, length in zip("xyz", (lx, ly, lz)):
        f.write(f"0 {length!r} {name}lo {name}hi\n")
    f.write(f"{xy!r} {xz!r} {yz!r} xy xz yz\n")
    f.write("\nAtoms # sphere\n\n")
    for i, (x, y, z, r) in enumerate(spheres):
        s = [v % 1.0 for v in solve(h, [x, y, z])]
        p = [sum(tri[k][m] * s[m] for m in range(3)) for k in range(3)]
        f.write(f"{i + 1} 1 {2 * r!r} 2500 {p[0]!r} {p[1]!r} {p[2]!r}\n")
