#!/usr/bin/env python3
"""The render's speed beside the viewer's window against the same render headless.

    python3 benches/ui_throughput.py BDPM_BINARY [PAIRS] [SECONDS]

Starts Xvfb on :99 (1600x1000). PAIRS times (default 3), in turn: opens the viewer on the
default scene in a fresh folder, leaves it idle for SECONDS (default 30), saves its EXR with
Ctrl+S and reads the iterations and seconds from the EXR's header; then renders the same
scene headless for the same seconds (`bdpm render --seconds`) and reads its JSON summary.
Prints iterations per second of each and the median of the pairs' ratios. Needs Xvfb and
xdotool.
"""

import json
import os
import statistics
import struct
import subprocess
import sys
import tempfile
import time

DISPLAY = ":99"


def exr_attributes(path):
    """The header attributes of an EXR: name -> (type, raw bytes)."""
    d = open(path, "rb").read()
    i, out = 8, {}
    while d[i] != 0:
        n = d.index(b"\0", i)
        t = d.index(b"\0", n + 1)
        size = struct.unpack("<i", d[t + 1:t + 5])[0]
        out[d[i:n].decode()] = (d[n + 1:t].decode(), d[t + 5:t + 5 + size])
        i = t + 5 + size
    return out


def viewer_rate(binary, scene, seconds, env):
    work = tempfile.mkdtemp(prefix="bdpm-ui-throughput-")
    env = dict(env, HOME=work, XDG_RUNTIME_DIR=work)
    v = subprocess.Popen([binary, "view", scene], cwd=work, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(seconds)
        subprocess.run(["xdotool", "search", "--name", "bdpm", "windowfocus", "--sync"],
                       env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        subprocess.run(["xdotool", "mousemove", "800", "500"], env=env)
        subprocess.run(["xdotool", "key", "ctrl+s"], env=env)
        for _ in range(200):
            exrs = [f for f in os.listdir(work) if f.endswith(".exr")]
            if exrs:
                time.sleep(0.5)
                a = exr_attributes(os.path.join(work, exrs[0]))
                its = struct.unpack("<i", a["iterations"][1])[0]
                secs = struct.unpack("<d", a["seconds"][1])[0]
                return its / secs
            time.sleep(0.1)
        raise SystemExit("the viewer wrote no EXR")
    finally:
        v.kill()
        v.wait()


def headless_rate(binary, scene, seconds):
    out = tempfile.mktemp(suffix=".json")
    subprocess.run([binary, "render", scene, "--seconds", str(seconds), "-q", "--summary", out],
                   check=True)
    s = json.load(open(out))
    return s["iterations"] / s["seconds"]


def main():
    binary = sys.argv[1]
    pairs = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    seconds = float(sys.argv[3]) if len(sys.argv) > 3 else 30.0
    scene = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "assets", "default.toml")
    xvfb = subprocess.Popen(["Xvfb", DISPLAY, "-screen", "0", "1600x1000x24"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.5)
    env = dict(os.environ, DISPLAY=DISPLAY)
    ratios = []
    try:
        for k in range(pairs):
            v = viewer_rate(binary, scene, seconds, env)
            h = headless_rate(binary, scene, seconds)
            ratios.append(v / h)
            print(f"pair {k + 1}: beside the window {v:.2f} it/s, headless {h:.2f} it/s: {v / h:.3f}")
    finally:
        xvfb.kill()
    print(f"median ratio over {pairs} pairs: {statistics.median(ratios):.3f}")


if __name__ == "__main__":
    main()
