#!/usr/bin/env bash
# Run every baseline and the bundled WM+AC on a dataset's split(s), score each run, enter the scores
# on the leaderboard and render the board. One command for the board the repository ships:
#
#   scripts/demo-leaderboard.sh work/demo/06_dataset            # val_seen, val_unseen (+ test, see below)
#   scripts/demo-leaderboard.sh work/demo/06_dataset val_seen   # chosen splits
#
# A split published without answers (test) is scored against its private manifest: MANIFEST_<split>
# names it, else <dataset>/../06_private/<split>_manifest.json (a build's layout) is used when it
# exists; with no split named, test is included exactly when that file exists.
#
# Environment: RUNS (predictions + scores, default work/leaderboard-runs), ENTRIES (default
# leaderboard/entries), BOARD (default leaderboard), LCVN (the lcvn-bench command, default
# .venv/bin/lcvn-bench). LPIPS / DreamSim weights are used when LCVN_BENCH_TORCH_HOME /
# LCVN_BENCH_DREAMSIM_CACHE point at them (otherwise those two metrics are reported as skipped).
#
# The oracle is run, checked (it must score ATE = RPE = 0 and SR = 1) and entered as the ceiling. Re-running is safe: baselines are deterministic, and a submission already entered
# is left as it is (--exist-ok), so the board does not change unless the data or the code did.
set -euo pipefail
if [ $# -lt 1 ]; then
  sed -n '2,12p' "$0" >&2
  exit 2
fi
DATASET=$(cd "$1" && pwd)  # absolute, before moving to the repository root
shift
cd "$(dirname "$0")/.."
PRIVATE="$DATASET/../06_private"
SPLITS=("$@")
if [ ${#SPLITS[@]} -eq 0 ]; then
  SPLITS=(val_seen val_unseen)
  [ -f "$PRIVATE/test_manifest.json" ] && SPLITS+=(test)
fi
LCVN=${LCVN:-.venv/bin/lcvn-bench}
PY=${PY:-.venv/bin/python}
RUNS=${RUNS:-work/leaderboard-runs}
ENTRIES=${ENTRIES:-leaderboard/entries}
BOARD=${BOARD:-leaderboard}
BASELINES=(stand-still straight constant-speed retrieval copy-last-frame)

for split in "${SPLITS[@]}"; do
  dir="$RUNS/$split"
  mkdir -p "$dir"
  manifest_var="MANIFEST_$split"
  manifest=${!manifest_var:-}
  if [ -z "$manifest" ] && [ -f "$PRIVATE/${split}_manifest.json" ]; then
    manifest="$PRIVATE/${split}_manifest.json"
  fi
  if [ -z "$manifest" ]; then
    manifest="$dir/$split.manifest.json"
    echo "== $split: ground-truth manifest -> $manifest"
    "$LCVN" manifest --dataset "$DATASET" --split "$split" --out "$manifest"
  fi
  echo "== $split: oracle (check only)"
  "$LCVN" baseline oracle --dataset "$DATASET" --split "$split" --manifest "$manifest" --out "$dir/oracle.jsonl"
  "$LCVN" score "$dir/oracle.jsonl" --manifest "$manifest" --split "$split" --out "$dir/oracle.scores.json"
  "$PY" - "$dir/oracle.scores.json" <<'PYEOF'
import json, sys
nav = json.load(open(sys.argv[1], encoding="utf-8"))["navigation"]
if not (abs(nav["ate_m"]) < 1e-9 and abs(nav["rpe_m"]) < 1e-9 and nav["sr"] == 1.0):
    sys.exit(f"oracle check failed: ATE {nav['ate_m']}, RPE {nav['rpe_m']}, SR {nav['sr']} (expected 0, 0, 1)")
print("oracle check: ATE = RPE = 0, SR = 1")
PYEOF
  # Entered as the ceiling every method is read against (its method block says it reads the GT).
  "$LCVN" leaderboard add "$dir/oracle.scores.json" --predictions "$dir/oracle.jsonl" --entries "$ENTRIES" --exist-ok
  for b in "${BASELINES[@]}"; do
    echo "== $split: $b"
    "$LCVN" baseline "$b" --dataset "$DATASET" --split "$split" --manifest "$manifest" --out "$dir/$b.jsonl"
    "$LCVN" score "$dir/$b.jsonl" --manifest "$manifest" --split "$split" --out "$dir/$b.scores.json"
    "$LCVN" leaderboard add "$dir/$b.scores.json" --predictions "$dir/$b.jsonl" --entries "$ENTRIES" --exist-ok
  done
  # the bundled reference model: tiny LCVN-AC inside the tiny LCVN-WM (lcvn_bench/models/checkpoints)
  echo "== $split: lcvn-wm-ac (bundled demo checkpoints)"
  "$LCVN" predict --model lcvn-wm-ac --checkpoint demo --dataset "$DATASET" --split "$split" --manifest "$manifest" \
    --out "$dir/lcvn-wm-ac.jsonl"
  "$LCVN" score "$dir/lcvn-wm-ac.jsonl" --manifest "$manifest" --split "$split" --out "$dir/lcvn-wm-ac.scores.json"
  "$LCVN" leaderboard add "$dir/lcvn-wm-ac.scores.json" --predictions "$dir/lcvn-wm-ac.jsonl" --entries "$ENTRIES" \
    --exist-ok
done
"$LCVN" leaderboard build --entries "$ENTRIES" --out "$BOARD"
"$LCVN" leaderboard check --entries "$ENTRIES" --out "$BOARD"
