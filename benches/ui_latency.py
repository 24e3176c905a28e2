#!/usr/bin/env python3
"""Key press to screen, measured from outside the viewer.

    python3 benches/ui_latency.py BDPM_BINARY [TRIALS] [--paused]

Starts Xvfb on :99 (1600x1000), opens the viewer on the default scene (its window at the top
left, every core rendering), waits 15 s, then TRIALS times (default 20): sends the key that
switches the view between the image (0) and the measured sigma (2) through XTEST, and polls a
64x64 patch at the image's centre through XGetImage (about a millisecond a poll) until it
shows the new view: the default scene is grey, the sigma view coloured, so the patch's mean
|R - B| tells them apart whatever the render does meanwhile. Prints the median and p95 of key
to screen. `--paused` pauses the render first (Space): the floor that drawing alone sets.
Needs Xvfb, xdotool, libX11 and libXtst.
"""

import ctypes
import ctypes.util
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

DISPLAY = ":99"


class XImage(ctypes.Structure):
    _fields_ = [
        ("width", ctypes.c_int),
        ("height", ctypes.c_int),
        ("xoffset", ctypes.c_int),
        ("format", ctypes.c_int),
        ("data", ctypes.POINTER(ctypes.c_ubyte)),
        ("byte_order", ctypes.c_int),
        ("bitmap_unit", ctypes.c_int),
        ("bitmap_bit_order", ctypes.c_int),
        ("bitmap_pad", ctypes.c_int),
        ("depth", ctypes.c_int),
        ("bytes_per_line", ctypes.c_int),
        ("bits_per_pixel", ctypes.c_int),
    ]


def main():
    binary = sys.argv[1]
    trials = int(sys.argv[2]) if len(sys.argv) > 2 else 20
    paused = "--paused" in sys.argv[3:]
    xvfb = subprocess.Popen(["Xvfb", DISPLAY, "-screen", "0", "1600x1000x24"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.5)
    home = tempfile.mkdtemp(prefix="bdpm-ui-latency-")  # a fresh HOME: no remembered view
    env = dict(os.environ, DISPLAY=DISPLAY, XDG_RUNTIME_DIR=home, HOME=home)
    scene = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "assets", "default.toml")
    viewer = subprocess.Popen([binary, "view", scene], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        x11 = ctypes.cdll.LoadLibrary("libX11.so.6")
        xtst = ctypes.cdll.LoadLibrary("libXtst.so.6")
        x11.XOpenDisplay.restype = ctypes.c_void_p
        x11.XDefaultRootWindow.restype = ctypes.c_ulong
        x11.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
        x11.XGetImage.restype = ctypes.POINTER(XImage)
        x11.XGetImage.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_int, ctypes.c_int,
                                  ctypes.c_uint, ctypes.c_uint, ctypes.c_ulong, ctypes.c_int]
        x11.XKeysymToKeycode.argtypes = [ctypes.c_void_p, ctypes.c_ulong]
        x11.XFlush.argtypes = [ctypes.c_void_p]
        x11.XSetInputFocus.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_int, ctypes.c_ulong]
        xtst.XTestFakeKeyEvent.argtypes = [ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_ulong]
        xtst.XTestFakeMotionEvent.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_ulong]
        d = x11.XOpenDisplay(DISPLAY.encode())
        root = x11.XDefaultRootWindow(d)
        time.sleep(15)
        # Focus the viewer: the pointer over its image (it has no window manager to give focus).
        subprocess.run(["xdotool", "search", "--name", "bdpm", "windowfocus"], env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        xtst.XTestFakeMotionEvent(d, 0, 1590, 990, 0)
        x11.XFlush(d)
        # The image's centre: the viewer's image panel sits right of its 300 px controls.
        cx, cy, n = 920, 260, 64

        def colourful():
            img = x11.XGetImage(d, root, cx - n // 2, cy - n // 2, n, n, 0xFFFFFF, 2)
            im = img.contents
            buf = ctypes.string_at(im.data, im.bytes_per_line * n)
            x11.XFree(im.data)
            x11.XFree(img)
            s = 0
            for y in range(0, n, 4):
                row = y * im.bytes_per_line
                for x in range(0, n, 4):
                    p = row + 4 * x
                    s += abs(buf[p] - buf[p + 2])  # B and R of a BGRX pixel
            return s / ((n // 4) ** 2)

        keys = {"0": x11.XKeysymToKeycode(d, 0x30), "2": x11.XKeysymToKeycode(d, 0x32)}
        if paused:  # Space pauses the render: the floor the drawing alone sets
            space = x11.XKeysymToKeycode(d, 0x20)
            xtst.XTestFakeKeyEvent(d, space, 1, 0)
            xtst.XTestFakeKeyEvent(d, space, 0, 0)
            x11.XFlush(d)
            time.sleep(1)
        lat = []
        for k in range(trials + 1):
            key = "2" if k % 2 == 0 else "0"
            want_colour = key == "2"
            t0 = time.perf_counter()
            xtst.XTestFakeKeyEvent(d, keys[key], 1, 0)
            xtst.XTestFakeKeyEvent(d, keys[key], 0, 0)
            x11.XFlush(d)
            while True:
                c = colourful()
                if (c > 20) == want_colour:
                    break
                if time.perf_counter() - t0 > 10:
                    sys.exit("the view did not change within 10 s")
            dt = (time.perf_counter() - t0) * 1e3
            if k > 0:  # the first switch warms the view's texture up
                lat.append(dt)
            time.sleep(0.3)
        lat.sort()
        p95 = lat[min(len(lat) - 1, int(round(0.95 * (len(lat) - 1))))]
        what = "render paused" if paused else "while rendering"
        print(f"key to screen ({what}; XTEST + XGetImage): median {statistics.median(lat):.1f} ms, "
              f"p95 {p95:.1f} ms, max {lat[-1]:.1f} ms over {len(lat)} switches")
    finally:
        viewer.terminate()
        viewer.wait()
        xvfb.terminate()
        shutil.rmtree(home, ignore_errors=True)


if __name__ == "__main__":
    main()
