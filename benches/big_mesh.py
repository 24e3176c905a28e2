#!/usr/bin/env python3
"""Write a displaced sphere of about 2 n^2 triangles as an OBJ, for start-up and memory
measurements of large meshes:  python3 benches/big_mesh.py 700 big.obj  (about 980k)."""
import math
import sys

n = int(sys.argv[1]) if len(sys.argv) > 1 else 700
out = sys.argv[2] if len(sys.argv) > 2 else "big.obj"
with open(out, "w") as f:
    for i in range(n + 1):
        th = math.pi * i / n
        for j in range(n + 1):
            ph = 2 * math.pi * j / n
            r = 0.3 * (1 + 0.05 * math.sin(7 * th) * math.cos(5 * ph))
            f.write("v %.6f %.6f %.6f\n" % (0.5 + r * math.sin(th) * math.cos(ph),
                                           0.5 + r * math.cos(th),
                                           0.5 + r * math.sin(th) * math.sin(ph)))
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j + 1
            b, c = a + 1, a + n + 1
            f.write("f %d %d %d\nf %d %d %d\n" % (a, c, b, b, c, c + 1))
