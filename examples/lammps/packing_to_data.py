"""Writes a conbal packing CSV (packing-final.csv of a run: three rows of the cell matrix H, then
x,y,z,radius in m) as a LAMMPS data file (atom_style sphere, glass beads of 2500 kg/m3), for the
comparison in docs/performance.md. Orthogonal cells only.

    python3 packing_to_data.py RUN/packing-final.csv pack.data
"""
import sys

src, dst = sys.argv[1], sys.argv[2]
rows = [l for l in open(src).read().splitlines() if l and not l.startswith("#")]
h = [[float(v) for v in r.split(",")] for r in rows[:3]]
if any(abs(h[a][b]) > 1e-12 * abs(h[a][a]) for a in range(3) for b in range(3) if a != b):
    sys.exit("packing_to_data.py: the cell is not orthogonal")
lengths = [h[a][a] for a in range(3)]
spheres = [[float(v) for v in r.split(",")] for r in rows[3:]]
with open(dst, "w") as f:
    f.write(f"conbal packing {src}\n\n{len(spheres)} atoms\n1 atom types\n\n")
    for name, length in zip("xyz", lengths):
        f.write(f"0 {length!r} {name}lo {name}hi\n")
    f.write("\nAtoms # sphere\n\n")
    for i, (x, y, z, r) in enumerate(spheres):
        p = [c % length for c, length in zip((x, y, z), lengths)]
        f.write(f"{i + 1} 1 {2 * r!r} 2500 {p[0]!r} {p[1]!r} {p[2]!r}\n")
