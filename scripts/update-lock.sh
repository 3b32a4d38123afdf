#!/usr/bin/env bash
# Re-resolve the environment on purpose and rewrite the locks that scripts/bootstrap.sh installs from:
# requirements.lock (the project's environment, without lcvn-bench itself) and
# requirements-label-studio.lock (the Label Studio server's). Run it after changing the dependencies
# in pyproject.toml, or to move to newer releases; review and commit the diff of both files.
#
#   scripts/update-lock.sh            # ~20 minutes: both environments are built from scratch
#
# The fresh environments are built in a temporary cache, so the one in use stays untouched; the
# next scripts/bootstrap.sh builds the environment of the new lock (its key includes the lock).
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
LCVN_BENCH_LOCK=none LCVN_BENCH_CACHE="$tmp" scripts/bootstrap.sh --label-studio >/dev/null
header="# Written by scripts/update-lock.sh ($(date -u +%Y-%m-%d), Python $("${PYTHON:-python3}" -c 'import platform; print(platform.python_version())')); edit pyproject.toml and re-run it, not this file."
{ echo "$header"; "$tmp"/venv-*/bin/pip freeze --all --exclude pip --exclude lcvn-bench; } >requirements.lock
{ echo "$header"; "$tmp"/label-studio-1.23.2/bin/pip freeze --all --exclude pip; } >requirements-label-studio.lock
# ./.venv pointed at the temporary environment: put it back on the locked one.
scripts/bootstrap.sh >/dev/null
git --no-pager diff --stat -- requirements.lock requirements-label-studio.lock
