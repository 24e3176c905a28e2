#!/usr/bin/env bash
# Fingerprints of what bdpm writes at a fixed number of iterations, for 1 and 2 threads:
# the EXR's pixel data (every channel, bit for bit) and the JSON summary with its
# timing-dependent fields removed (seconds, the timing model, the plan, the suggestion,
# the phases outside the iterations, the memory estimate).
# Run it before and after a change that must not alter the output, and diff the two lists:
#   bash benches/identity.sh target/release/bdpm > before.txt
set -euo pipefail
BIN="${1:-target/release/bdpm}"
cd "$(dirname "$0")/.."
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
for scene in assets/paper_cornell.toml assets/caustics.toml assets/cornell_color.toml; do
  for threads in 1 2; do
    name="$(basename "$scene" .toml)-t$threads"
    "$BIN" render "$scene" --iters 6 --width 48 --height 40 --threads "$threads" --seed 7 \
      --out "$tmp/$name.exr" --summary "$tmp/$name.json" >/dev/null 2>&1
    pix="$(python3 - "$tmp/$name.exr" <<'PY'
import hashlib, struct, sys
d = open(sys.argv[1], "rb").read()
# The header ends at the first empty attribute name after the magic and version; the
# offset table and chunks follow. Hash everything past the header (the pixel data).
i = 8
while d[i] != 0:
    n = d.index(b"\0", i); t = d.index(b"\0", n + 1)
    size = struct.unpack("<i", d[t + 1:t + 5])[0]
    i = t + 5 + size
# The offset table follows; its first entry says where the chunks begin. Offsets are
# taken relative to it, so a header attribute of another length (the seconds) changes
# nothing here.
start = i + 1
first = struct.unpack("<Q", d[start:start + 8])[0]
n = (first - start) // 8
offs = struct.unpack("<%dQ" % n, d[start:first])
h = hashlib.sha256(struct.pack("<%dQ" % n, *[o - first for o in offs]))
h.update(d[first:])
print(h.hexdigest()[:16])
PY
)"
    js="$(python3 - "$tmp/$name.json" <<'PY'
import hashlib, json, sys
drop = {"seconds_per_iteration", "seconds", "timing_model", "plan", "suggestion",
        "wall_seconds", "elapsed_seconds", "iteration_seconds", "memory_peak_bytes",
        "peak_rss_bytes", "outside",
        # The memory estimate counts the camera-pass scratch the threads reserved, which
        # depends on which thread took which rows.
        "estimate_bytes"}
def clean(v):
    if isinstance(v, dict):
        return {k: clean(x) for k, x in v.items() if k not in drop}
    if isinstance(v, list):
        return [clean(x) for x in v]
    return v
j = clean(json.load(open(sys.argv[1])))
print(hashlib.sha256(json.dumps(j, sort_keys=True).encode()).hexdigest()[:16])
PY
)"
    echo "$name exr $pix json $js"
  done
done
