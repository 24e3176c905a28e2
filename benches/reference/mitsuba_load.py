#!/usr/bin/env python3
"""Load a bare OBJ into a Mitsuba 3 scene (scalar_rgb, one diffuse mesh, a point light, a
32x32 film), as bdpm takes it with `bdpm render MESH.obj`: the yardstick of
benches/startup.sh. Needs the `mitsuba` package from the Python package index.

    python3 benches/reference/mitsuba_load.py MESH.obj
"""
import sys
import time

t0 = time.perf_counter()
import mitsuba as mi  # noqa: E402

mi.set_variant("scalar_rgb")
t1 = time.perf_counter()
mi.load_dict({
    "type": "scene",
    "integrator": {"type": "path", "max_depth": 10},
    "sensor": {
        "type": "perspective",
        "fov": 40,
        "to_world": mi.ScalarTransform4f().look_at(
            origin=[0.5, 0.5, 2.5], target=[0.5, 0.5, 0.5], up=[0, 1, 0]),
        "film": {"type": "hdrfilm", "width": 32, "height": 32},
    },
    "mesh": {"type": "obj", "filename": sys.argv[1], "bsdf": {"type": "diffuse"}},
    "light": {"type": "point", "position": [0.5, 0.95, 0.5],
              "intensity": {"type": "rgb", "value": 1.0}},
})
t2 = time.perf_counter()
print(f"import {t1 - t0:.3f} s, load {t2 - t1:.3f} s")
