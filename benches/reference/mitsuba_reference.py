#!/usr/bin/env python3
"""An independent reference for a bdpm scene, rendered by Mitsuba 3's particle tracer.

    python3 benches/reference/mitsuba_reference.py SCENE.toml WIDTH HEIGHT SEEDS SPP OUT.exr

Mitsuba 3 is on the Python package index (`pip install mitsuba`). The scene must be what the
bdpm scenes of the paper are: one OBJ whose materials are all the same gray Lambert (its
MTL's Kd, no emission) and point lights. The camera, the lights and the longest path
(`max_length`) are read from the TOML; the pixel filter is a box, as bdpm's pixel sampling
is. The particle tracer (light paths splatted to the camera) is the method that converges on
a point light close to a wall, where a path tracer's next-event estimate has the light's
1/d^2 as a heavy tail.

The EXR holds R, G, B (the mean of SEEDS independent renders of SPP samples per pixel) and
what bdpm's reference loader reads to take the reference's own noise out of an error
(`sigma.measured`, the spread of one render, and `count.iterations`, the renders): the
bdpm error split then subtracts the reference's variance (docs/noise-model.md §7).
"""
import os
import sys
import time
import tomllib

import mitsuba as mi
import numpy as np

mi.set_variant("scalar_rgb")


def fail(msg):
    sys.exit(f"mitsuba_reference.py: {msg}")


def gray_of_mtl(path):
    kd = set()
    with open(path) as f:
        for line in f:
            w = line.split()
            if w and w[0] == "Kd":
                kd.add(tuple(float(x) for x in w[1:4]))
            if w and w[0] == "Ke" and any(float(x) != 0 for x in w[1:4]):
                fail(f"{path}: an emissive material; only point lights are supported")
    if len(kd) != 1:
        fail(f"{path}: materials differ ({sorted(kd)}); one gray Lambert is supported")
    return list(kd.pop())


def scene_dict(toml_path, width, height, spp):
    with open(toml_path, "rb") as f:
        t = tomllib.load(f)
    base = os.path.dirname(os.path.abspath(toml_path))
    meshes = t.get("mesh", [])
    if len(meshes) != 1:
        fail(f"{toml_path}: {len(meshes)} meshes; one OBJ is supported")
    obj = os.path.join(base, meshes[0]["obj"])
    mtl = None
    with open(obj) as f:
        for line in f:
            if line.startswith("mtllib"):
                mtl = os.path.join(os.path.dirname(obj), line.split(None, 1)[1].strip())
    if mtl is None:
        fail(f"{obj}: no mtllib")
    kd = gray_of_mtl(mtl)
    cam = t["camera"]
    d = {
        "type": "scene",
        "integrator": {
            "type": "ptracer",
            "max_depth": int(t.get("render", {}).get("max_length", 10)),
        },
        "sensor": {
            "type": "perspective",
            "fov": float(cam["vfov_deg"]),
            "fov_axis": "y",
            "to_world": mi.ScalarTransform4f().look_at(
                origin=cam["eye"], target=cam["target"], up=cam["up"]
            ),
            "film": {
                "type": "hdrfilm",
                "width": width,
                "height": height,
                "rfilter": {"type": "box"},
                "pixel_format": "rgb",
            },
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "mesh": {
            "type": "obj",
            "filename": obj,
            "face_normals": True,
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": kd}},
        },
    }
    for k, l in enumerate(t.get("light", [])):
        if l.get("type") != "point":
            fail(f"{toml_path}: light {k} is {l.get('type')}; only point lights are supported")
        d[f"light{k}"] = {
            "type": "point",
            "position": l["position"],
            "intensity": {"type": "rgb", "value": l["intensity"]},
        }
    return d


def main():
    if len(sys.argv) != 7:
        fail(__doc__.strip().splitlines()[2].strip())
    toml_path, out = sys.argv[1], sys.argv[6]
    width, height, seeds, spp = (int(x) for x in sys.argv[2:6])
    if seeds < 2:
        fail("SEEDS must be at least 2 (the spread of the renders is the reference's noise)")
    scene = mi.load_dict(scene_dict(toml_path, width, height, spp))
    renders = []
    start = time.time()
    for s in range(seeds):
        renders.append(np.array(mi.render(scene, seed=1000 + s), dtype=np.float64))
        print(f"render {s + 1}/{seeds}: {time.time() - start:.0f} s", file=sys.stderr)
    a = np.stack(renders)
    mean = a.mean(axis=0)
    y = a @ np.array([0.2126, 0.7152, 0.0722])
    sigma = y.std(axis=0, ddof=1)
    chans = np.dstack([mean, sigma, np.full(sigma.shape, float(seeds))]).astype(np.float32)
    bmp = mi.Bitmap(
        chans,
        pixel_format=mi.Bitmap.PixelFormat.MultiChannel,
        channel_names=["R", "G", "B", "sigma.measured", "count.iterations"],
    )
    tmp = out + ".tmp.exr"
    bmp.write(tmp)
    os.replace(tmp, out)
    rel = (sigma**2 / seeds) / np.maximum(y.mean(axis=0) ** 2, 1e-30)
    print(
        f"wrote {out}: {seeds} x {spp} spp in {time.time() - start:.0f} s, "
        f"median relative variance of the mean {np.median(rel):.2e}",
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()
