"""One list of sources: every list is derived from ``sources.specs.SPECS``; sources/ and streams/
sit below ingest/ (no import of the pipeline from the readers)."""

from __future__ import annotations

import ast
from pathlib import Path

import lcvn_bench
from lcvn_bench import records
from lcvn_bench.sources.registry import READERS
from lcvn_bench.sources.specs import SPECS

PKG = Path(lcvn_bench.__file__).parent


def test_every_source_list_is_the_specs_table():
    assert records.SOURCES == tuple(SPECS) == tuple(READERS)
    assert set(records.SEEN_SOURCES) | set(records.UNSEEN_SOURCES) == set(SPECS)
    assert not set(records.SEEN_SOURCES) & set(records.UNSEEN_SOURCES)
    for name, spec in SPECS.items():
        reader = READERS[name]
        assert reader.name == name == spec.name
        assert reader.mean_step_m == spec.mean_step_m == records.MEAN_STEP_M[name]
        assert reader.yaw_offset_rad == spec.yaw_offset_rad
        if spec.container == "bag":
            assert reader.preset.image_topics == spec.image_topics  # type: ignore[attr-defined]


def test_ingest_help_lists_every_source():
    from typer.testing import CliRunner

    from lcvn_bench.cli.main import app

    out = CliRunner().invoke(app, ["ingest", "--help"], env={"COLUMNS": "200"}).output
    flat = " ".join(out.split())
    for name in SPECS:
        assert name in flat


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_readers_and_streams_never_import_the_ingest_pipeline():
    for sub in ("sources", "streams"):
        for f in (PKG / sub).glob("*.py"):
            bad = {m for m in _imports(f) if m == "lcvn_bench.ingest" or m.startswith("lcvn_bench.ingest.")}
            assert not bad, f"{f.relative_to(PKG)} imports {bad}"
    for f in (PKG / "streams").glob("*.py"):
        bad = {m for m in _imports(f) if m.startswith("lcvn_bench.sources")}
        assert not bad, f"{f.relative_to(PKG)} imports {bad}"


def test_a_new_sources_folder_rule_lives_in_its_specs_entry(tmp_path, monkeypatch):
    from lcvn_bench.sources.registry import match_layout
    from lcvn_bench.sources.specs import SourceSpec

    bag = tmp_path / "mybot_runs" / "a.bag"
    bag.parent.mkdir()
    bag.write_bytes(b"")
    spec = SourceSpec(
        name="mybot",
        title="MyBot",
        container="bag",
        layout="mybot_runs/<stem>.bag",
        parent_pattern="mybot_runs",
        parent_hint="in mybot_runs/",
    )
    monkeypatch.setitem(SPECS, "mybot", spec)
    assert match_layout(bag, check_topics=False) == ("mybot", "bag in mybot_runs/ (MyBot layout)")
