#!/usr/bin/env python3
"""Write an OBJ of uneven triangles for `raywave bench rays --mesh`: N boxes (12 triangles
each) scattered in [-1, 1]^3, sizes spread over 2.5 orders of magnitude and each side
stretched 0.05-3x, so neighbouring triangles differ in area by up to 10^6. The UV spheres of
`bench rays` are uniform; this mesh shows what a BVH builder's quality passes are worth.

    python3 bench/uneven_boxes.py OUT.obj [N=60000] [SEED=7]
"""
import random
import sys


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    path = sys.argv[1]
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 60000
    rng = random.Random(int(sys.argv[3]) if len(sys.argv) > 3 else 7)
    # The corners of a box, index = 4 (x high) + 2 (y high) + (z high), and its faces as
    # quads counter-clockwise from outside.
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    with open(path, "w") as out:
        out.write(f"# {n} uneven boxes (bench/uneven_boxes.py)\n")
        first = 1
        for _ in range(n):
            s = 10 ** rng.uniform(-3, -0.5)
            half = [s * rng.uniform(0.05, 3) for _ in range(3)]
            c = [rng.uniform(-1, 1) for _ in range(3)]
            for dx in (-half[0], half[0]):
                for dy in (-half[1], half[1]):
                    for dz in (-half[2], half[2]):
                        out.write(f"v {c[0] + dx:.6f} {c[1] + dy:.6f} {c[2] + dz:.6f}\n")
            for a, b, cc, d in faces:
                out.write(f"f {a + first} {b + first} {cc + first}\nf {a + first} {cc + first} {d + first}\n")
            first += 8


if __name__ == "__main__":
    main()
