#!/usr/bin/env bash
# Start-up on large meshes beside Mitsuba 3 (#32's comparison): a displaced sphere of about
# 2 N^2 triangles (benches/big_mesh.py), then whole processes in turn with farm-bench, on
# one core and on two: `bdpm render MESH.obj --iters 1 --width 32 --height 32` (load, tree,
# one iteration, the EXR) against Mitsuba's load of the same file into a scene
# (benches/reference/mitsuba_load.py: the interpreter, the import, the OBJ, its tree).
#
#   bash benches/startup.sh BIN PYTHON_WITH_MITSUBA [N ...]     (N: 707 ~1e6, 1414 ~4e6)
# Environment: RUNS (pairs per figure, default 3).
set -euo pipefail
BIN="$(realpath "$1")"
PY="$2"
shift 2
sizes="${*:-707 1414}"
cd "$(dirname "$0")/.."
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
for n in $sizes; do
  mesh="$tmp/sphere-$n.obj"
  python3 benches/big_mesh.py "$n" "$mesh"
  echo "== $(grep -c '^f ' "$mesh") triangles ($(du -m "$mesh" | cut -f1) MB)"
  for cpus in 0 0,1; do
    echo "-- cores $cpus: A = bdpm, B = Mitsuba"
    farm-bench -n "${RUNS:-3}" --warmup 1 --pin "$cpus" --timeout 600 \
      --vs "$PY $PWD/benches/reference/mitsuba_load.py $mesh" \
      -- "$BIN" render "$mesh" --iters 1 --width 32 --height 32 -q --out "$tmp/o.exr"
  done
done
