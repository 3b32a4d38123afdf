#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment, and this clone's ./.venv on top of it.
#
# The environment is slow to build (torch, transformers, Ray: several GB), so it lives in a cache
# directory keyed by a hash of its inputs (pyproject.toml, the lock, this script, the Python
# version) and is reused by every clone on the machine until an input changes. Each clone's ./.venv
# is a thin environment on top of it with the editable install of that clone (seconds to make).
#
# Every package version comes from requirements.lock (requirements-label-studio.lock for the Label
# Studio server), used as pip constraints, so two machines install the same set; the locks change
# only on purpose: scripts/update-lock.sh re-resolves them (docs/install.md).
#
#   scripts/bootstrap.sh                 # project venv -> .venv
#   scripts/bootstrap.sh --label-studio  # also the Label Studio server venv (its own, ~1 GB)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
CACHE=${LCVN_BENCH_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/lcvn-bench}
mkdir -p "$CACHE"
# LCVN_BENCH_LOCK=none resolves afresh (scripts/update-lock.sh does, to write new locks).
LOCK=${LCVN_BENCH_LOCK:-requirements.lock}
LS_LOCK=${LCVN_BENCH_LOCK:-requirements-label-studio.lock}
constraints() { [ "$1" = none ] || printf -- '-c\n%s\n' "$PWD/$1"; }
for f in "$LOCK" "$LS_LOCK"; do
  [ "$f" = none ] || [ -f "$f" ] || { echo "bootstrap: $f is missing (restore it from git, or run scripts/update-lock.sh)" >&2; exit 2; }
done
mapfile -t pin < <(constraints "$LOCK")
mapfile -t ls_pin < <(constraints "$LS_LOCK")

# The key covers what decides the installed set: the dependency tables of pyproject.toml (not the
# tool settings beside them), the lock, the install steps below and the interpreter.
deps=$("$PY" -c 'import json, sys, tomllib; p = tomllib.load(open("pyproject.toml", "rb"))["project"]; print(json.dumps([p["dependencies"], p["optional-dependencies"], sys.version], sort_keys=True))')
key=$( { echo "$deps"; cat "$LOCK" 2>/dev/null || echo "$LOCK"; sed -n '/^if \[ ! -f "$venv\/.complete" \]/,/^fi/p' scripts/bootstrap.sh; } | sha256sum | cut -c1-16)
venv="$CACHE/venv-$key"
if [ ! -f "$venv/.complete" ]; then
  echo "bootstrap: building the environment in $venv (first time only: several minutes)" >&2
  rm -rf "$venv.partial"
  "$PY" -m venv "$venv.partial"
  # torch/torchvision: the pair that installs and imports together on these machines
  # (see docs/install.md); pip takes them from the local wheel cache where it has one.
  "$venv.partial/bin/pip" install -q "${pin[@]}" --upgrade "setuptools>=69" wheel
  "$venv.partial/bin/pip" install -q "${pin[@]}" "torch==2.14.1" "torchvision==0.29.1"
  "$venv.partial/bin/pip" install -q "${pin[@]}" ".[all,test]"
  "$venv.partial/bin/pip" uninstall -q -y lcvn-bench
  rm -rf "$venv"
  mv "$venv.partial" "$venv"
  # A venv records its own path in its scripts: rewrite the .partial prefix after the move.
  grep -rlI "$venv.partial" "$venv/bin" | xargs -r sed -i "s#$venv.partial#$venv#g"
  touch "$venv/.complete"
fi

# ./.venv is this clone's own small environment layered on the shared one: it sees the shared
# site-packages through a .pth file and holds only the editable install of this clone, so two
# clones on one machine never run each other's sources.
if [ -L .venv ] || [ "$(cat .venv/.lcvn-base 2>/dev/null)" != "$venv" ]; then
  rm -rf .venv
  "$venv/bin/python" -m venv --without-pip .venv
  site_dir=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
  base_site=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
  echo "import site; site.addsitedir('$base_site')" >"$site_dir/_lcvn_bench_shared_env.pth"
  # The shared environment's commands (pytest, ruff, mypy, ...), run by this clone's interpreter.
  for f in "$venv"/bin/*; do
    name=$(basename "$f")
    case "$name" in python*|pip*|activate*|Activate*|lcvn-bench) continue ;; esac
    if head -c2 "$f" | grep -q '#!'; then
      { echo "#!$PWD/.venv/bin/python"; tail -n +2 "$f"; } >".venv/bin/$name"
      chmod +x ".venv/bin/$name"
    else
      ln -s "$f" ".venv/bin/$name"
    fi
  done
  echo "$venv" >.venv/.lcvn-base
fi
"$venv/bin/pip" --python .venv/bin/python install -q --no-deps --no-build-isolation -e . >/dev/null

if [ "${1:-}" = "--label-studio" ]; then
  # One path (scripts/labelstudio-server.sh finds it there); .complete holds the key of the lock it
  # was installed from, so a new lock rebuilds it (beside, then moved into place).
  lsv="$CACHE/label-studio-1.23.2"
  ls_key=$( { cat "$LS_LOCK" 2>/dev/null || echo "$LS_LOCK"; "$PY" -c 'import sys; print(sys.version)'; } | sha256sum | cut -c1-16)
  if [ "$(cat "$lsv/.complete" 2>/dev/null)" != "$ls_key" ]; then
    echo "bootstrap: installing the Label Studio server into $lsv (first time only: ~9 minutes)" >&2
    rm -rf "$lsv.partial"
    "$PY" -m venv "$lsv.partial"
    "$lsv.partial/bin/pip" install -q "${ls_pin[@]}" "label-studio==1.23.2"
    rm -rf "$lsv"
    mv "$lsv.partial" "$lsv"
    grep -rlI "$lsv.partial" "$lsv/bin" | xargs -r sed -i "s#$lsv.partial#$lsv#g"
    echo "$ls_key" >"$lsv/.complete"
  fi
  echo "$lsv"
fi
