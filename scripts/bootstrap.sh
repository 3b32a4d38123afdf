#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment and link it at ./.venv.
#
# The environment is slow to build (torch, transformers, Ray: several GB), so it lives in a cache
# directory keyed by a hash of its inputs (pyproject.toml, this script, the Python version) and is
# reused by every clone on the machine until an input changes. Only the editable install of the
# package itself is redone per clone, which takes seconds.
#
#   scripts/bootstrap.sh                 # project venv -> .venv
#   scripts/bootstrap.sh --label-studio  # also the Label Studio server venv (its own, ~1 GB)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
CACHE=${LCVN_BENCH_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/lcvn-bench}
mkdir -p "$CACHE"

# The key covers what decides the installed set: the dependency tables of pyproject.toml (not the
# tool settings beside them), the install steps below and the interpreter.
deps=$("$PY" -c 'import json, sys, tomllib; p = tomllib.load(open("pyproject.toml", "rb"))["project"]; print(json.dumps([p["dependencies"], p["optional-dependencies"], sys.version], sort_keys=True))')
key=$( { echo "$deps"; sed -n '/^if \[ ! -f "$venv\/.complete" \]/,/^fi/p' scripts/bootstrap.sh; } | sha256sum | cut -c1-16)
venv="$CACHE/venv-$key"
if [ ! -f "$venv/.complete" ]; then
  echo "bootstrap: building the environment in $venv (first time only: several minutes)" >&2
  rm -rf "$venv.partial"
  "$PY" -m venv "$venv.partial"
  # torch/torchvision: the pair that installs and imports together on these machines
  # (see docs/install.md); pip takes them from the local wheel cache where it has one.
  "$venv.partial/bin/pip" install -q --upgrade "setuptools>=69" wheel
  "$venv.partial/bin/pip" install -q "torch==2.14.1" "torchvision==0.29.1"
  "$venv.partial/bin/pip" install -q ".[all,test]"
  "$venv.partial/bin/pip" uninstall -q -y lcvn-bench
  rm -rf "$venv"
  mv "$venv.partial" "$venv"
  # A venv records its own path in its scripts: rewrite the .partial prefix after the move.
  grep -rlI "$venv.partial" "$venv/bin" | xargs -r sed -i "s#$venv.partial#$venv#g"
  touch "$venv/.complete"
fi
ln -sfn "$venv" .venv
# Point the shared environment at this clone's sources.
.venv/bin/pip install -q --no-deps --no-build-isolation -e . >/dev/null

if [ "${1:-}" = "--label-studio" ]; then
  lsv="$CACHE/label-studio-1.23.2"
  if [ ! -f "$lsv/.complete" ]; then
    echo "bootstrap: installing the Label Studio server into $lsv (first time only: ~9 minutes)" >&2
    rm -rf "$lsv"
    "$PY" -m venv "$lsv"
    "$lsv/bin/pip" install -q "label-studio==1.23.2"
    touch "$lsv/.complete"
  fi
  echo "$lsv"
fi
