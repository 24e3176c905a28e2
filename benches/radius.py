#!/usr/bin/env python3
"""The radius as a decision, measured against an independent reference.

    python3 benches/radius.py BIN REF.exr SECONDS SEEDS [decide|truth]

The paper's box at 64x64 from the scene's counts (NF 100000, NB 4), REF.exr a reference of
it at 64x64 (benches/reference/mitsuba_reference.py renders one with Mitsuba 3).

decide (the default): for each seed, `suggest --budget SECONDS` picks (NF, NB, r); where it
moves the radius, the counts-only suggestion (the same counts rounds at the scene's radius)
and the triple are rendered for SECONDS each, in turn, and their total errors against the
reference compared. Where it keeps the radius both are the same render, and the ratio is 1.

truth: for each seed, the counts the counts-only suggestion reaches, rendered for SECONDS at
each radius the decision tries; the measured total error per radius against the predicted
one, both over the error at the scene's radius (their weights differ: the prediction weighs
as the plan does, the measurement as the error split does; the ratios compare).

The total error is the error split's relative MSE less the reference's own variance
(docs/noise-model.md §7): variance + bias^2 of the render.
"""
import json
import os
import statistics
import subprocess
import sys
import tempfile

SCENE = "assets/paper_cornell.toml"
BASE = ["--width", "64", "--height", "64", "--nf", "100000", "--nb", "4"]


def run(args):
    p = subprocess.run(args, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"{' '.join(args)}\n{p.stderr}")


def suggest(bdpm, seconds, seed, tmp):
    out = os.path.join(tmp, f"s{seed}.json")
    run([bdpm, "suggest", SCENE, *BASE, "--budget", str(seconds), "--seed", str(seed),
         "--summary", out, "-q"])
    with open(out) as f:
        return json.load(f)


def error(bdpm, ref, nf, nb, radius, seconds, seed, tmp):
    out = os.path.join(tmp, "r.json")
    run([bdpm, "render", SCENE, "--width", "64", "--height", "64", "--nf", str(nf),
         "--nb", str(nb), "--radius", repr(radius), "--seconds", str(seconds),
         "--seed", str(seed), "--reference", ref, "--summary", out, "-q"])
    with open(out) as f:
        e = json.load(f)["reference"]
    return e["rel_mse"]["value"] - e["reference_variance"]


def main():
    if len(sys.argv) not in (5, 6):
        sys.exit(__doc__.strip().splitlines()[2].strip())
    bdpm, ref, seconds, seeds = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
    mode = sys.argv[5] if len(sys.argv) == 6 else "decide"
    with tempfile.TemporaryDirectory() as tmp:
        if mode == "decide":
            ratios = []
            for seed in range(1, seeds + 1):
                s = suggest(bdpm, seconds, seed, tmp)
                d = s["radius_decision"]
                b = d["points"][d["base"]]
                line = (f"seed {seed}: counts-only NF {b['nf']} NB {b['nb']}; "
                        f"{'x%.2f' % d['factor'] if d['recommended'] else 'radius kept'} "
                        f"(predicted {d['predicted_gain']:.2f}x, guaranteed "
                        f"{d['guaranteed_gain']:.2f}x)")
                if not d["recommended"]:
                    ratios.append(1.0)
                    bp = d["points"][d["best_predicted"]]
                    print(line + f"; best predicted x{bp['factor']:.2f} "
                          f"{b['error_at_budget'] / bp['error_at_budget']:.2f}x: the same render, "
                          f"ratio 1; {d['decided_by']}", flush=True)
                    continue
                c = d["points"][d["chosen"]]
                e_counts = error(bdpm, ref, b["nf"], b["nb"], b["radius"], seconds, seed + 500, tmp)
                e_triple = error(bdpm, ref, c["nf"], c["nb"], c["radius"], seconds, seed + 500, tmp)
                ratios.append(e_counts / e_triple)
                print(line + f": NF {c['nf']} NB {c['nb']}; measured total error "
                      f"{e_counts:.3e} -> {e_triple:.3e}, {e_counts / e_triple:.2f}x", flush=True)
            moved = sum(1 for r in ratios if r != 1.0)
            print(f"budget {seconds} s, {seeds} seeds: the radius moved in {moved}; "
                  f"measured gain over the counts-only suggestion: median "
                  f"{statistics.median(ratios):.2f}x, least {min(ratios):.2f}x")
        elif mode == "truth":
            table = {}
            for seed in range(1, seeds + 1):
                s = suggest(bdpm, seconds, seed, tmp)
                d = s["radius_decision"]
                b = d["points"][d["base"]]
                for p in d["points"]:
                    e = error(bdpm, ref, b["nf"], b["nb"], p["radius"], seconds, seed + 500, tmp)
                    table.setdefault(p["factor"], []).append((e, p["error_at_budget"]))
                base = table[1.0][-1]
                row = "  ".join(
                    f"x{f:.2f} {v[-1][0] / base[0]:.2f} ({v[-1][1] / base[1]:.2f})"
                    for f, v in sorted(table.items()))
                print(f"seed {seed} NF {b['nf']} NB {b['nb']}: measured (predicted) error "
                      f"over the scene radius's: {row}", flush=True)
            print(f"budget {seconds} s, {seeds} seeds, medians of the measured total error "
                  f"(and of the predicted), over the scene radius's:")
            n = len(table[1.0])
            for f, v in sorted(table.items()):
                m = statistics.median(v[k][0] / table[1.0][k][0] for k in range(n))
                p = statistics.median(v[k][1] / table[1.0][k][1] for k in range(n))
                print(f"  x{f:.2f}: measured {m:.3f}  predicted {p:.3f}")
        else:
            sys.exit(f"unknown mode {mode}: decide or truth")


if __name__ == "__main__":
    main()
