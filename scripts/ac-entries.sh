#!/usr/bin/env bash
# Train the tiny LCVN-AC inside tiny LCVN-WMs and enter WM+AC (and WM+AC without the instruction)
# on the leaderboard, next to stand-still, straight and retrieval on the same splits:
#
#   scripts/ac-entries.sh DATASET WM_RUN WM_NOLANG_RUN
#   scripts/ac-entries.sh work/demo-train/06_dataset runs/wm-tiny runs/wm-tiny-nolang
#
# WM_RUN / WM_NOLANG_RUN are runs of `lcvn-bench train wm --preset tiny` (the second with
# --option use_language=false); a missing one is trained here first (WM_STEPS steps). The agents are
# trained with `lcvn-bench train ac --preset tiny` for AC_STEPS steps (the preset's default: 400).
# Splits: val_seen, val_unseen, and test when <dataset>/../06_private/test_manifest.json exists.
#
# Environment: RUNS (default work/ac-runs), ENTRIES (default leaderboard/entries), LCVN (default
# .venv/bin/lcvn-bench), AC_STEPS, WM_STEPS (default 1500), SEED (default 0).
# Entries name the preset, the steps and the dataset in their method description: tiny models on
# the synthetic demo data, not results comparable with the paper's.
set -euo pipefail
if [ $# -lt 3 ]; then
  sed -n '2,17p' "$0" >&2
  exit 2
fi
DATASET=$(cd "$1" && pwd)
WM=$2
WM_NOLANG=$3
cd "$(dirname "$0")/.."
LCVN=${LCVN:-.venv/bin/lcvn-bench}
RUNS=${RUNS:-work/ac-runs}
ENTRIES=${ENTRIES:-leaderboard/entries}
WM_STEPS=${WM_STEPS:-1500}
SEED=${SEED:-0}
AC_STEPS_OPT=()
[ -n "${AC_STEPS:-}" ] && AC_STEPS_OPT=(--max-steps "$AC_STEPS")
PRIVATE="$DATASET/../06_private"
SPLITS=(val_seen val_unseen)
[ -f "$PRIVATE/test_manifest.json" ] && SPLITS+=(test)
mkdir -p "$RUNS"

[ -f "$WM/model/config.json" ] || "$LCVN" train wm --preset tiny --dataset "$DATASET" --out "$WM" --max-steps "$WM_STEPS" --seed "$SEED"
[ -f "$WM_NOLANG/model/config.json" ] || "$LCVN" train wm --preset tiny --dataset "$DATASET" --out "$WM_NOLANG" \
  --max-steps "$WM_STEPS" --seed "$SEED" --option use_language=false

echo "== training LCVN-AC (with instructions) in $WM"
"$LCVN" train ac --preset tiny --wm "$WM" --dataset "$DATASET" --out "$RUNS/ac" --seed "$SEED" "${AC_STEPS_OPT[@]}"
echo "== training LCVN-AC (without instructions) in $WM_NOLANG"
"$LCVN" train ac --preset tiny --wm "$WM_NOLANG" --dataset "$DATASET" --out "$RUNS/ac-noins" --seed "$SEED" \
  --option use_language=false "${AC_STEPS_OPT[@]}"

for split in "${SPLITS[@]}"; do
  dir="$RUNS/$split"
  mkdir -p "$dir"
  if [ -f "$PRIVATE/${split}_manifest.json" ]; then
    manifest="$PRIVATE/${split}_manifest.json"
  else
    manifest="$dir/$split.manifest.json"
    "$LCVN" manifest --dataset "$DATASET" --split "$split" --out "$manifest"
  fi
  for run in ac ac-noins; do
    echo "== $split: lcvn-wm-ac ($run)"
    "$LCVN" predict --model lcvn-wm-ac --checkpoint "$RUNS/$run" --dataset "$DATASET" --split "$split" \
      --manifest "$manifest" --seed "$SEED" --out "$dir/$run.jsonl"
    "$LCVN" score "$dir/$run.jsonl" --manifest "$manifest" --split "$split" --out "$dir/$run.scores.json"
    "$LCVN" leaderboard add "$dir/$run.scores.json" --predictions "$dir/$run.jsonl" --entries "$ENTRIES" --exist-ok
  done
  for b in stand-still straight retrieval; do
    echo "== $split: $b"
    "$LCVN" baseline "$b" --dataset "$DATASET" --split "$split" --manifest "$manifest" --out "$dir/$b.jsonl"
    "$LCVN" score "$dir/$b.jsonl" --manifest "$manifest" --split "$split" --out "$dir/$b.scores.json"
    "$LCVN" leaderboard add "$dir/$b.scores.json" --predictions "$dir/$b.jsonl" --entries "$ENTRIES" --exist-ok
  done
done
# the comparison table of this run (SR / ATE / RPE per split and method)
.venv/bin/python - "$RUNS" "${SPLITS[@]}" <<'PYEOF'
import json, sys
from pathlib import Path
runs, splits = Path(sys.argv[1]), sys.argv[2:]
print(f"{'split':<11} {'method':<34} {'SR':>6} {'ATE m':>8} {'RPE m':>8}")
for split in splits:
    for name in ("ac", "ac-noins", "stand-still", "straight", "retrieval"):
        f = runs / split / f"{name}.scores.json"
        if f.is_file():
            s = json.loads(f.read_text())
            nav = s["navigation"]
            label = {"ac": "WM+AC", "ac-noins": "WM+AC (no instruction)"}.get(name, name)
            print(f"{split:<11} {label:<34} {nav['sr']:>6.3f} {nav['ate_m']:>8.3f} {nav['rpe_m']:>8.3f}")
PYEOF
