"""``lcvn-bench --help`` (and the help of light commands) must not import the heavy optional packages."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("torch", "transformers", "datasets", "label_studio_sdk")

_PROBE = r"""
import json, sys
from lcvn_bench.cli.main import main
try:
    main(json.loads(sys.argv[1]))
except SystemExit as exc:
    code = exc.code
else:
    code = 0
heavy = json.loads(sys.argv[2])
print("\n@@" + json.dumps({"code": code, "loaded": sorted(m for m in heavy if m in sys.modules)}))
"""


def _probe(argv: list[str], modules: tuple[str, ...] = HEAVY) -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(argv), json.dumps(modules)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    help_text, _, tail = proc.stdout.rpartition("\n@@")
    result = json.loads(tail)
    result["help"] = help_text
    return result


@pytest.mark.parametrize("argv", [["--help"], ["inspect", "--help"]])
def test_help_does_not_import_heavy_packages(argv: list[str]) -> None:
    result = _probe(argv)
    assert result["code"] == 0
    assert "Usage" in result["help"]
    assert result["loaded"] == [], f"`lcvn-bench {' '.join(argv)}` imported {result['loaded']}"


def test_probe_detects_imported_modules() -> None:
    """The probe itself works: modules the CLI does import are reported."""
    result = _probe(["--help"], modules=("typer", "lcvn_bench.errors", "not_a_module_xyz"))
    assert result["loaded"] == ["lcvn_bench.errors", "typer"]


_PROBE_MODULE = r"""
import json, sys, importlib
import typer
mod = importlib.import_module(sys.argv[1])
app = typer.Typer()
app.callback()(lambda: None)
mod.register(app)
try:
    app(args=json.loads(sys.argv[2]))
except SystemExit as exc:
    code = exc.code
else:
    code = 0
heavy = json.loads(sys.argv[3])
print("\n@@" + json.dumps({"code": code, "loaded": sorted(m for m in heavy if m in sys.modules)}))
"""


@pytest.mark.parametrize(
    "module, argv",
    [
        ("lcvn_bench.cli.lcvn_folder", ["import-lcvn", "--help"]),
        ("lcvn_bench.cli.inspect", ["inspect", "--help"]),
    ],
)
def test_command_module_help_is_light(module: str, argv: list[str]) -> None:
    """Command groups not (yet) on the root app: their help alone stays light too."""
    mods = (*HEAVY, "rosbags", "h5py", "pyarrow")
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE_MODULE, module, json.dumps(argv), json.dumps(mods)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    help_text, _, tail = proc.stdout.rpartition("\n@@")
    result = json.loads(tail)
    assert result["code"] == 0 and "Usage" in help_text
    assert result["loaded"] == []


def test_no_test_skips_an_import_of_the_project_itself() -> None:
    """``importorskip`` on lcvn_bench would turn a broken module into a skip: import it plainly."""
    import re
    from pathlib import Path

    here = Path(__file__).parent
    hits = [
        f"{p.name}:{i}"
        for p in sorted(here.glob("*.py"))
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if re.search(r"importorskip\(\s*[\"']lcvn_bench", line)
    ]
    assert hits == []
