"""Leaderboard: add / build / check round trip, validation, ordering, paper rows, self-contained HTML."""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from pathlib import Path

import pytest
from test_baselines_data import make_dataset

from lcvn_bench.errors import StoreError, UsageError
from lcvn_bench.leaderboard import add_entry, build_board, load_entries, render_board, stale_files
from lcvn_bench.leaderboard.paper import TABLE1, TABLE2, paper_rows
from lcvn_bench.leaderboard.render import PAPER_HEADING
from lcvn_bench.predictors.runner import run_predictor
from lcvn_bench.scoring.manifest import manifest_from_dataset
from lcvn_bench.scoring.score import score_predictions


@pytest.fixture(scope="module")
def scored(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Real scores.json files of three baselines on the tiny dataset (val_seen), plus their predictions."""
    root = tmp_path_factory.mktemp("lb")
    ds = make_dataset(root / "ds")
    manifest = manifest_from_dataset(ds, "val_seen")
    out: dict[str, Path] = {}
    for name, opts in (
        ("stand-still", {}),
        ("straight", {}),
        ("copy-last-frame", {"one_step": False, "rollout_steps": 2}),
    ):
        preds = run_predictor(name, ds, "val_seen", root / f"{name}.jsonl", manifest=manifest, options=opts)
        scores = score_predictions(preds, manifest)
        path = root / f"{name}.scores.json"
        path.write_text(json.dumps(scores), encoding="utf-8")
        out[name] = path
        out[name + ".jsonl"] = preds
    return out


def _variant(src: Path, dst: Path, *, name: str, sr: float, ate: float, **top: object) -> Path:
    """A scores.json like ``src`` for another method (distinct predictions hash), with chosen SR/ATE."""
    s = json.loads(src.read_text(encoding="utf-8"))
    s = copy.deepcopy(s)
    s["method"]["name"] = name
    s["navigation"]["sr"], s["navigation"]["ate_m"] = sr, ate
    s["predictions_sha256"] = hashlib.sha256(name.encode()).hexdigest()
    s.update(top)
    dst.write_text(json.dumps(s), encoding="utf-8")
    return dst


def _board(tmp_path: Path, scored: dict[str, Path]) -> tuple[Path, Path]:
    entries, out = tmp_path / "board" / "entries", tmp_path / "board"
    for name in ("stand-still", "straight", "copy-last-frame"):
        add_entry(scored[name], entries, predictions_path=scored[name + ".jsonl"])
    return entries, out


def test_add_build_check_round_trip(tmp_path: Path, scored: dict[str, Path]) -> None:
    entries, out = _board(tmp_path, scored)
    assert len(load_entries(entries)) == 3
    e = json.loads(next(entries.glob("val_seen--straight--*.json")).read_text())
    assert e["protocol"]["name"] == "lcvn-v2" and len(e["protocol"]["sha256"]) == 64
    assert e["method"]["name"] == "straight" and e["split"] == "val_seen"
    assert e["lcvn_bench_version"] and e["manifest_sha256"] and e["predictions_sha256"]
    assert stale_files(entries, out) == ["README.md", "index.html", "paper/lcvn_paper.json"]
    build_board(entries, out)
    assert stale_files(entries, out) == []
    md = (out / "README.md").read_text(encoding="utf-8")
    assert "## Navigation: val_seen" in md and "### Imagination: val_seen" in md


def test_check_detects_a_stale_board(tmp_path: Path, scored: dict[str, Path]) -> None:
    from lcvn_bench.cli.main import main

    entries, out = _board(tmp_path, scored)
    build_board(entries, out)
    args = ["leaderboard", "check", "--entries", str(entries), "--out", str(out)]
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 0
    _variant(scored["straight"], tmp_path / "new.json", name="newcomer", sr=0.5, ate=0.3)
    add_entry(tmp_path / "new.json", entries)
    assert stale_files(entries, out) == ["README.md", "index.html"]
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 1
    build_board(entries, out)
    (out / "index.html").write_text((out / "index.html").read_text() + " ", encoding="utf-8")  # hand edit
    assert stale_files(entries, out) == ["index.html"]


def test_check_message_is_one_line(
    tmp_path: Path, scored: dict[str, Path], capsys: pytest.CaptureFixture
) -> None:
    from lcvn_bench.cli.main import main

    entries, out = _board(tmp_path, scored)
    with pytest.raises(SystemExit):
        main(["leaderboard", "check", "--entries", str(entries), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "stale" in err and "leaderboard build" in err


def test_duplicates_and_bad_scores_are_rejected(tmp_path: Path, scored: dict[str, Path]) -> None:
    entries, _ = _board(tmp_path, scored)
    with pytest.raises(UsageError, match="already exists"):
        add_entry(scored["straight"], entries)
    kept = next(entries.glob("val_seen--straight--*.json"))
    before = kept.read_bytes()
    assert add_entry(scored["straight"], entries, exist_ok=True) == kept and kept.read_bytes() == before
    with pytest.raises(UsageError, match="is not the file"):
        add_entry(_variant(scored["straight"], tmp_path / "v.json", name="v", sr=0, ate=1), entries,
                  predictions_path=scored["straight.jsonl"])  # fmt: skip
    bad_hash = {"name": "lcvn-v1", "sha256": "0" * 64}
    with pytest.raises(UsageError, match="not the shipped"):
        add_entry(
            _variant(scored["straight"], tmp_path / "p.json", name="p", sr=0, ate=1, protocol=bad_hash),
            entries,
        )
    unknown = {"name": "lcvn-v9", "sha256": "0" * 64}
    with pytest.raises(UsageError, match="unknown protocol"):
        add_entry(
            _variant(scored["straight"], tmp_path / "u.json", name="u", sr=0, ate=1, protocol=unknown),
            entries,
        )
    with pytest.raises(UsageError, match="compat"):
        add_entry(_variant(scored["straight"], tmp_path / "t.json", name="t", sr=0, ate=1,
                           length_policy="truncate", leaderboard_eligible=False), entries)  # fmt: skip
    with pytest.raises(UsageError, match="not on the board"):
        add_entry(
            _variant(scored["straight"], tmp_path / "tr.json", name="tr", sr=0, ate=1, split="train"), entries
        )
    with pytest.raises(UsageError, match="finite number"):
        add_entry(_variant(scored["straight"], tmp_path / "n.json", name="n", sr=None, ate=1), entries)
    (tmp_path / "junk.json").write_text("[1, 2", encoding="utf-8")
    with pytest.raises(UsageError, match="not a readable"):
        add_entry(tmp_path / "junk.json", entries)
    assert len(load_entries(entries)) == 3
    # A hand-edited entry file that breaks the format is named when the board is built.
    f = next(entries.glob("val_seen--straight--*.json"))
    f.write_text(f.read_text().replace('"hold"', '"truncate"'), encoding="utf-8")
    with pytest.raises(StoreError, match=re.escape(f.name)):
        load_entries(entries)


def _nav_order(md: str, title: str) -> list[str]:
    block = md.split(f"## Navigation: {title}\n", 1)[1].split("\n## ", 1)[0].split("\n### ", 1)[0]
    rows = [line.split(" | ")[1] for line in block.splitlines() if re.match(r"^\| \d+ \|", line)]
    return [re.match(r"^`+ ?(.*?) ?`+", cell).group(1) for cell in rows]  # names are code spans


def test_sorted_by_sr_then_ate_and_manifests_never_mixed(tmp_path: Path, scored: dict[str, Path]) -> None:
    entries = tmp_path / "entries"
    src = scored["straight"]
    for name, sr, ate in (("a", 0.2, 0.9), ("b", 0.4, 1.5), ("c", 0.2, 0.5), ("d", 0.0, 0.1)):
        add_entry(_variant(src, tmp_path / f"{name}.json", name=name, sr=sr, ate=ate), entries)
    other = "f" * 64  # the same split scored against another ground truth
    add_entry(_variant(src, tmp_path / "z.json", name="z", sr=1.0, ate=0.0, manifest_sha256=other), entries)
    md = render_board(load_entries(entries))["README.md"].decode()
    titles = re.findall(r"^## Navigation: (.+)$", md, flags=re.M)
    assert len(titles) == 2 and all(t.startswith("val_seen (manifest ") for t in titles)
    by_title = {t: _nav_order(md, t) for t in titles}
    assert sorted(by_title.values()) == [["b", "c", "a", "d"], ["z"]]


def test_paper_rows_are_separate_and_match_the_transcription(tmp_path: Path, scored: dict[str, Path]) -> None:
    entries, out = _board(tmp_path, scored)
    build_board(entries, out)
    md = (out / "README.md").read_text(encoding="utf-8")
    scored_part, paper_part = md.split(f"## {PAPER_HEADING}", 1)
    assert "## " not in paper_part.replace("### ", "")  # the paper section is last
    for method, _, _ in TABLE1 + TABLE2:
        assert method not in scored_part
    assert (
        "Diamond + LCVN-AC | 4 | 1.35 | 0.42 | 0.18 | 2.84 | 0.95 | 0.09 | 2.05 | 0.58 | 0.14" in paper_part
    )
    assert "**LCVN-WM** | 4 | 0.435 | 20.316 | 0.189 | 0.078 | 0.293 | 11.527 | 0.315 | 0.127" in paper_part
    data = json.loads((out / "paper" / "lcvn_paper.json").read_text(encoding="utf-8"))
    assert data == paper_rows() and data["reproduced"] is False
    t1, t2 = data["tables"]
    assert (t1["label"], t2["label"]) == ("tab:planning_sota", "tab:frame_generation")
    uni = next(r for r in t1["rows"] if r["method"] == "LCVN-Uni" and r["context_frames"] == 2)
    assert uni["splits"]["val_unseen"]["ATE"] == {"value": 1.21, "column": "Validation Unseen / ATE↓"}
    assert uni["headline"] is True
    assert {s for r in t2["rows"] for s in r["splits"]} == {"val_seen"}
    html = (out / "index.html").read_text(encoding="utf-8")
    head, paper_html = html.split('<section class="paper"', 1)
    assert all(m not in head for m, _, _ in TABLE1 + TABLE2)
    assert "LCVN-WM (w/o ins) + LCVN-AC" in paper_html


def test_html_is_self_contained_and_sortable(tmp_path: Path, scored: dict[str, Path]) -> None:
    entries, out = _board(tmp_path, scored)
    build_board(entries, out)
    html = (out / "index.html").read_text(encoding="utf-8")
    assert not re.search(r"https?://", html)
    assert not re.search(r"\bsrc\s*=|<link\b|@import|url\(", html, flags=re.I)
    # copy-last-frame competes in imagination only: not a point of the navigation scatter
    assert html.count("<svg") == 1 and html.count("<circle") == 2
    # navigation, not ranked in navigation, imagination, paper tables 1 and 2
    assert html.count('<table class="sortable') == 5
    assert "<script>" in html and "addEventListener('click'" in html


def test_rendering_is_deterministic(tmp_path: Path, scored: dict[str, Path]) -> None:
    entries, out = _board(tmp_path, scored)
    first = render_board(load_entries(entries))
    # Other file names (so another listing order) and a rebuild later give the same bytes.
    moved = tmp_path / "moved"
    moved.mkdir()
    for i, f in enumerate(sorted(entries.glob("*.json"), reverse=True)):
        (moved / f"{i}-{f.name}").write_bytes(f.read_bytes())
    assert render_board(load_entries(moved)) == first
    build_board(entries, out)
    assert {p: (out / p).read_bytes() for p in first} == first


def test_an_empty_board_still_shows_the_paper(tmp_path: Path) -> None:
    (tmp_path / "entries").mkdir()
    build_board(tmp_path / "entries", tmp_path)
    md = (tmp_path / "README.md").read_text(encoding="utf-8")
    assert "No scored entries yet" in md and PAPER_HEADING in md
    with pytest.raises(UsageError, match="does not exist"):
        build_board(tmp_path / "nope", tmp_path)


def test_scatter_labels_of_tied_methods_do_not_overlap() -> None:
    from lcvn_bench.leaderboard.html import LABEL_H, place_labels

    # two methods tie exactly, a third sits a few pixels below them, a fourth far below
    pts = [(100, 50, "oracle"), (100, 50, "oracle-copy"), (102, 56, "straight"), (300, 200, "retrieval")]
    labels = place_labels(pts, legend_x=430, top=14)
    assert [t for *_, t in labels] == ["oracle", "oracle-copy", "straight", "retrieval"]
    assert labels[0][:2] == labels[1][:2] == (100, 50)  # the tie: both lines joined to its point
    baselines = [ly for _, _, _, ly, _ in labels]
    assert all(b - a >= LABEL_H for a, b in itertools.pairwise(baselines))  # one line each, in order
    assert all(lx == 430 for _, _, lx, _, _ in labels)  # one column right of the plot: off the ticks
    assert labels[3][3] == 200 + 4  # a label with room stays level with its point


def test_board_tables_scroll_instead_of_overflowing() -> None:
    from lcvn_bench.leaderboard.html import CSS, render_html

    html = render_html([])
    assert html.count('<div class="scroll"><table') == html.count("<table")
    assert ".scroll{overflow-x:auto" in CSS and "svg{max-width:100%" in CSS


def test_entries_of_an_older_protocol_are_shown_apart(tmp_path: Path, scored: dict[str, Path]) -> None:
    from lcvn_bench.scoring.protocol import load_protocol

    entries, out = _board(tmp_path, scored)
    v1 = load_protocol("lcvn-v1").record()
    old = _variant(
        scored["straight"], tmp_path / "old.json", name="old-method", sr=0.99, ate=0.01, protocol=v1
    )
    add_entry(old, entries)
    build_board(entries, out)
    md = (out / "README.md").read_text(encoding="utf-8")
    current = md.index("## Navigation: val_seen\n")
    apart = md.index("## Navigation: val_seen, scored under lcvn-v1 (shown apart")
    assert current < apart
    # the v1 entry (best SR) is ranked in its own table only, never above the v2 entries
    assert "old-method" not in md[current:apart] and "old-method" in md[apart:]
    assert "old-method" not in _nav_order(md, "val_seen")
