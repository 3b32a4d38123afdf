#!/usr/bin/env bash
# Train tiny LCVN-WMs and tiny LCVN-AC agents inside them on the training-scale demo, and enter
# WM+AC on its leaderboard next to stand-still, straight and retrieval on the same splits:
#
#   lcvn-bench build-dataset --demo --routes 8 --out work/demo-train
#   scripts/ac-entries.sh work/demo-train/06_dataset
#
# Variants (one WM and one agent each, except k2-bc*, k2-nostop and k2-lowadv, which train an agent in
# k2's WM):
#   k1, k2, k4     WM context k = 1, 2, 4                            val_seen, val_unseen, test
#   k2-nolang      WM and agent trained without the instruction      val_seen, val_unseen
#   k2-notime      the WM's dt input zeroed                          val_seen, val_unseen
#   k2-bc          the agent's GT phase only (behaviour cloning),    val_seen, val_unseen
#                  in k2's WM: what the WM phase adds
#   k2-nostop      k2's agent without the stop head (the released    val_seen, val_unseen
#                  stop rule and the cap alone), in k2's WM
#   k2-bc-nostop   k2-bc without the stop head: what the stop head   val_seen, val_unseen
#                  adds to behaviour cloning
#   k2-lowadv      k2's agent with the WM-phase advantage weighted   val_seen, val_unseen
#                  5x less (advantage_scale 0.02), in k2's WM
# test is predicted only when <dataset>/../06_private/test_manifest.json exists (a build's layout).
#
# Environment: RUNS (runs, predictions and scores, default work/ac), ENTRIES (default
# leaderboard/demo-train/entries; "" scores without entering), LCVN (default .venv/bin/lcvn-bench), PY (.venv/bin/python),
# WM_STEPS (default: the WM preset's, 6000), AC_STEPS (default: the AC preset's, 2000), SEED (0),
# VARIANTS (default "k1 k2 k4 k2-nolang k2-notime"), BASELINES (1; 0 skips the baselines, for a
# second process running other variants beside the first). A run whose checkpoint reached its
# planned step is not trained again, so the script can be re-run after an interruption.
# The entries say they are tiny models on the synthetic demo data (their method block).
set -euo pipefail
if [ $# -lt 1 ]; then
  sed -n "2,29p" "$0" >&2
  exit 2
fi
DATASET=$(cd "$1" && pwd)
cd "$(dirname "$0")/.."
LCVN=${LCVN:-.venv/bin/lcvn-bench}
PY=${PY:-.venv/bin/python}
RUNS=${RUNS:-work/ac}
ENTRIES=${ENTRIES-leaderboard/demo-train/entries}
SEED=${SEED:-0}
VARIANTS=(${VARIANTS:-k1 k2 k4 k2-nolang k2-notime})
AC_STEPS_OPT=()
[ -n "${AC_STEPS:-}" ] && AC_STEPS_OPT=(--max-steps "$AC_STEPS")
WM_STEPS_OPT=()
[ -n "${WM_STEPS:-}" ] && WM_STEPS_OPT=(--max-steps "$WM_STEPS")
PRIVATE="$DATASET/../06_private"
mkdir -p "$RUNS/eval"

wm_variant() { case $1 in k2-bc* | k2-nostop | k2-lowadv) echo k2 ;; *) echo "$1" ;; esac; }
wm_run() { echo "$RUNS/wm-$(wm_variant "$1")"; }
wm_options() {
  case $1 in
    k1) echo "--option context=1" ;;
    k2) echo "" ;;
    k4) echo "--option context=4" ;;
    k2-nolang) echo "--option use_language=false" ;;
    k2-notime) echo "--option use_time=false" ;;
    *) echo "unknown variant $1" >&2; exit 2 ;;
  esac
}
ac_options() {
  case $1 in
    k2-nolang) echo "--option use_language=false" ;;
    k2-bc) echo "--option gt_phase_fraction=1.0" ;;
    k2-nostop) echo "--option stop_head=false" ;;
    k2-bc-nostop) echo "--option gt_phase_fraction=1.0 --option stop_head=false" ;;
    k2-lowadv) echo "--option advantage_scale=0.02" ;;
    *) echo "" ;;
  esac
}
splits() {
  case $1 in
    k1|k2|k4) echo "val_seen val_unseen" && [ -f "$PRIVATE/test_manifest.json" ] && echo test || true ;;
    *) echo "val_seen val_unseen" ;;
  esac
}
manifest() {  # the split's ground truth: the private one of a blind split, else built here
  if [ -f "$PRIVATE/$1_manifest.json" ]; then
    echo "$PRIVATE/$1_manifest.json"
  else
    [ -f "$RUNS/eval/$1.manifest.json" ] || "$LCVN" manifest --dataset "$DATASET" --split "$1" \
      --out "$RUNS/eval/$1.manifest.json" >&2
    echo "$RUNS/eval/$1.manifest.json"
  fi
}
finished() {  # a run folder whose checkpoint reached the step count its run.json planned
  "$PY" - "$1" <<'PYEOF'
import json, sys
from pathlib import Path
run = Path(sys.argv[1])
try:
    done = json.loads((run / "checkpoint" / "trainer.json").read_text())["step"]
    planned = json.loads((run / "run.json").read_text())["train"]["max_steps"]
except (OSError, KeyError, ValueError):
    sys.exit(1)
sys.exit(0 if done >= planned else 1)
PYEOF
}
enter() {  # predictions file, split, manifest: score and add to the board
  "$LCVN" score "$1" --manifest "$3" --split "$2" --out "${1%.jsonl}.scores.json"
  [ -n "$ENTRIES" ] || return 0
  "$LCVN" leaderboard add "${1%.jsonl}.scores.json" --predictions "$1" --entries "$ENTRIES" --exist-ok
}

for v in "${VARIANTS[@]}"; do
  # shellcheck disable=SC2046
  finished "$(wm_run "$v")" || "$LCVN" train wm --preset tiny --dataset "$DATASET" \
    --out "$(wm_run "$v")" --seed "$SEED" $(wm_options "$(wm_variant "$v")") "${WM_STEPS_OPT[@]}"
  # shellcheck disable=SC2046
  finished "$RUNS/ac-$v" || "$LCVN" train ac --preset tiny --wm "$(wm_run "$v")" \
    --dataset "$DATASET" --out "$RUNS/ac-$v" --seed "$SEED" $(ac_options "$v") "${AC_STEPS_OPT[@]}"
  for split in $(splits "$v"); do
    echo "== $split: WM+AC $v"
    out="$RUNS/eval/$split--ac-$v.jsonl"
    "$LCVN" predict --model lcvn-wm-ac --checkpoint "$RUNS/ac-$v" --dataset "$DATASET" --split "$split" \
      --manifest "$(manifest "$split")" --seed "$SEED" --out "$out"
    enter "$out" "$split" "$(manifest "$split")"
  done
done
for split in val_seen val_unseen $([ -f "$PRIVATE/test_manifest.json" ] && echo test); do
  [ "${BASELINES:-1}" = 1 ] || break
  for b in stand-still straight constant-speed retrieval; do
    echo "== $split: $b"
    out="$RUNS/eval/$split--$b.jsonl"
    "$LCVN" baseline "$b" --dataset "$DATASET" --split "$split" --manifest "$(manifest "$split")" --out "$out"
    enter "$out" "$split" "$(manifest "$split")"
  done
done
# the comparison table of this run: SR / ATE / RPE per split and method
"$PY" - "$RUNS/eval" <<'PYEOF'
import json, sys
from pathlib import Path
print(f"{'split':<11} {'method':<36} {'SR':>6} {'ATE m':>8} {'RPE m':>8} {'stop':>5} {'steps':>6}")
for f in sorted(Path(sys.argv[1]).glob("*.scores.json")):
    s = json.loads(f.read_text())
    nav, split = s["navigation"], f.name.split("--")[0]
    name = f.name.split("--")[1].removesuffix(".scores.json")
    print(f"{split:<11} {name:<36} {nav['sr']:>6.3f} {nav['ate_m']:>8.3f} {nav['rpe_m']:>8.3f} "
          f"{nav.get('stop_rate', float('nan')):>5.2f} {nav.get('mean_pred_steps', float('nan')):>6.1f}")
PYEOF
