#!/usr/bin/env bash
# Does the suggestion decide, and is it right? (README, "When the estimates can't be trusted")
#
#   bash benches/advice.sh [BIN] [part...]
#
# Parts (all by default):
#   paper    the paper's box at 64x64 and NF 100000, NB 4: is a change recommended, and at
#            equal time does it lower the total error (variance + bias^2) against a long
#            reference rendered with another seed, or REF (an EXR of the same size: an
#            independent one from benches/reference/mitsuba_reference.py), its own variance
#            taken out?
#   timing   the timing model against measurement: over 10 pilots (the paper's box, 128x128,
#            NF 20000, NB 4), the predicted ratio of seconds per iteration at counts 2x and 4x
#            away (NF up, or NF down and NB up) over the current counts' against the measured
#            one (medians over 48 iterations, each rendered right after the current counts:
#            the first 16 iterations of a process fault in a fresh block plane each, and are
#            not the render's steady state).
#            UNDESIGNED=1: the model a render at fixed counts fits from its phases instead.
#   converge the paper's box and the tame box (light 9 cm lower): apply the recommendation
#            until bdpm keeps the counts, then count over seeds how often it recommends a
#            further change (and, where it does, the measured speed-up from --validate).
# Environment: REF_SECONDS (reference, default 240), BUDGETS (equal-time seconds, "2 8"),
# RENDER_SEEDS ("11 12 13 14 15"),
# SEEDS_TAME, SEEDS_PAPER (seeds per check at the converged counts: 20 and 10), PILOT_ITERS
# (suggest's --pilot-iters; its default where unset).
set -euo pipefail
BIN="$(realpath "${1:-target/release/bdpm}")"
EXTREF="${REF:+$(realpath "$REF")}"
shift || true
parts="${*:-paper converge timing}"
cd "$(dirname "$0")/.."
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
SIZE=(--width 64 --height 64)
PAPER=assets/paper_cornell.toml
TAME=tests/data/paper_low_light.toml

# suggest SCENE NF NB SEED [extra...] -> the summary's path
suggest() {
  local scene="$1" nf="$2" nb="$3" seed="$4"
  shift 4
  local out="$tmp/s-$(basename "$scene" .toml)-$nf-$nb-$seed.json"
  # One round per call: the loop below applies the steps itself.
  "$BIN" suggest "$scene" "${SIZE[@]}" --nf "$nf" --nb "$nb" --seed "$seed" --quiet --rounds 1 \
    ${PILOT_ITERS:+--pilot-iters "$PILOT_ITERS"} --summary "$out" "$@" >/dev/null
  echo "$out"
}
field() { jq -r "$1" "$2"; }

if [[ " $parts " == *" paper "* ]]; then
  echo "== the paper's box, 64x64, NF 100000, NB 4"
  s="$(suggest $PAPER 100000 4 1)"
  nf="$(field .suggestion.nf "$s")"
  nb="$(field .suggestion.nb "$s")"
  echo "suggest: NF $nf NB $nb, predicted $(field '.suggestion.predicted_speedup' "$s" | cut -c1-5)x," \
    "guaranteed $(field '.suggestion.guaranteed_speedup' "$s" | cut -c1-5)x," \
    "recommended $(field .suggestion.recommended "$s")"
  echo "  decided by: $(field .suggestion.decided_by "$s")"
  ref="$tmp/ref.exr"
  if [[ -n "$EXTREF" ]]; then
    ref="$EXTREF"
    echo "reference: $REF"
  else
    "$BIN" render $PAPER "${SIZE[@]}" --nf 100000 --nb 4 --seed 999 --seconds "${REF_SECONDS:-240}" \
      --quiet --out "$ref" >/dev/null
  fi
  for t in ${BUDGETS:-2 8}; do
    ratios=()
    for seed in ${RENDER_SEEDS:-11 12 13 14 15}; do
      for c in "100000 4" "$nf $nb"; do
        set -- $c
        "$BIN" render $PAPER "${SIZE[@]}" --nf "$1" --nb "$2" --seed "$seed" --seconds "$t" \
          --quiet --reference "$ref" --summary "$tmp/r-$1-$2.json" >/dev/null
      done
      # Relative MSE less the reference's own variance: variance + bias^2 of the render.
      err='.reference.rel_mse.value - (.reference.reference_variance // 0)'
      a="$(field "$err" "$tmp/r-100000-4.json")"
      b="$(field "$err" "$tmp/r-$nf-$nb.json")"
      ratios+=("$(jq -n "$a / $b")")
      echo "  ${t} s, seed $seed: relative MSE current $a, suggested $b, ratio $(jq -n "$a / $b" | cut -c1-5)x"
    done
    echo "  ${t} s: median ratio $(printf '%s\n' "${ratios[@]}" | jq -s 'sort | if length % 2 == 1 then .[length / 2 | floor] else (.[length / 2 - 1] + .[length / 2]) / 2 end' | cut -c1-5)x over ${#ratios[@]} seeds"
  done
fi

# converge SCENE NF NB: apply recommendations (seed 1) until bdpm keeps the counts.
converge() {
  local scene="$1" nf="$2" nb="$3" round s
  for round in 1 2 3 4 5 6 7 8; do
    s="$(suggest "$scene" "$nf" "$nb" 1)"
    echo "  round $round: NF $nf NB $nb -> $(field .suggestion.decided_by "$s")" >&2
    [[ "$(field .suggestion.recommended "$s")" == true ]] || break
    nf="$(field .suggestion.nf "$s")"
    nb="$(field .suggestion.nb "$s")"
  done
  echo "$nf $nb"
}

# recount SCENE NF NB N: over seeds 101..100+N, how often is a further change recommended?
recount() {
  local scene="$1" nf="$2" nb="$3" n="$4" k=0 seed s
  for ((seed = 101; seed <= 100 + n; seed++)); do
    s="$(suggest "$scene" "$nf" "$nb" "$seed")"
    if [[ "$(field .suggestion.recommended "$s")" == true ]]; then
      k=$((k + 1))
      v="$(suggest "$scene" "$nf" "$nb" "$seed" --validate 4)"
      echo "  seed $seed: recommended NF $(field .suggestion.nf "$v") NB $(field .suggestion.nb "$v")," \
        "measured speed-up $(field .validation.measured_speedup "$v" | cut -c1-5)x" \
        "(guaranteed $(field .suggestion.guaranteed_speedup "$v" | cut -c1-5)x)"
    fi
  done
  echo "  a further change recommended in $k of $n seeds"
}

if [[ " $parts " == *" converge "* ]]; then
  for spec in "$TAME 100000 4 ${SEEDS_TAME:-20}" "$PAPER 100000 4 ${SEEDS_PAPER:-10}"; do
    set -- $spec
    echo "== $1 from NF $2 NB $3: apply until kept"
    read -r cnf cnb < <(converge "$1" "$2" "$3")
    echo "  converged: NF $cnf NB $cnb"
    recount "$1" "$cnf" "$cnb" "$4"
  done
fi

if [[ " $parts " == *" timing "* ]]; then
  echo "== the timing model at 2x and 4x: predicted / measured ratio of seconds per iteration"
  T128=(--width 128 --height 128)
  within2=0; within4=0; n2=0; n4=0
  for seed in $(seq 21 30); do
    sj="$tmp/t-$seed.json"
    if [[ -n "${UNDESIGNED:-}" ]]; then
      # The model a render at fixed counts fits from its phases (what the viewer has).
      "$BIN" render $PAPER "${T128[@]}" --nf 20000 --nb 4 --seed "$seed" --iters 48 \
        --components every --quiet --summary "$sj" >/dev/null
    else
      "$BIN" suggest $PAPER "${T128[@]}" --nf 20000 --nb 4 --seed "$seed" --rounds 1 --quiet \
        ${PILOT_ITERS:+--pilot-iters "$PILOT_ITERS"} --summary "$sj" >/dev/null
    fi
    line="  seed $seed:"
    for c in "2 40000 4" "2 10000 8" "4 80000 4" "4 5000 16"; do
      set -- $c
      f="$1"; nf="$2"; nb="$3"
      for k in base new; do
        if [[ $k == base ]]; then a=20000; b=4; else a=$nf; b=$nb; fi
        "$BIN" render $PAPER "${T128[@]}" --nf "$a" --nb "$b" --iters 48 --seed "$seed" \
          --components every --quiet --summary "$tmp/m-$k.json" >/dev/null
      done
      r="$(jq -n --slurpfile m "$sj" --slurpfile b "$tmp/m-base.json" --slurpfile n "$tmp/m-new.json" \
        --argjson nf "$nf" --argjson nb "$nb" '
        ($m[0].timing_model) as $t | (128 * 128) as $p |
        def T(f; b): $t.t0 + $t.t_light * f + $p * b * ($t.t_camera + $t.t_merge * f);
        (T($nf; $nb) / T(20000; 4)) /
          ($n[0].seconds_per_iteration.total / $b[0].seconds_per_iteration.total)')"
      ok="$(jq -n "($r - 1) | fabs <= (if $f == 2 then 0.10 else 0.20 end)")"
      line+=" ${f}x($nf,$nb) $(printf '%.3f' "$r")"
      if [[ $f == 2 ]]; then n2=$((n2 + 1)); [[ $ok == true ]] && within2=$((within2 + 1)); fi
      if [[ $f == 4 ]]; then n4=$((n4 + 1)); [[ $ok == true ]] && within4=$((within4 + 1)); fi
    done
    echo "$line"
  done
  echo "  within 10% at 2x: $within2 of $n2; within 20% at 4x: $within4 of $n4"
fi
