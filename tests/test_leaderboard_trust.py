"""A board that can be trusted: held-out checks, hostile entries, what competes where.

- Held out means held out: a method's training record (``scoring.heldout``) is compared with the
  trajectories it is scored on; ``leaderboard add`` refuses an overlap unless told to enter it
  marked; an entry without a record is "unknown" and marked; a training run's checkpoint carries
  its record.
- The markdown board renders every user-supplied text literally (checked with a CommonMark + GFM
  table renderer); scorer checks are recognised under any disguise of their name.
- Navigation tables rank only methods that navigate; variants of one method are told apart.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from test_baselines_data import make_dataset

from lcvn_bench.dataset.rows import iter_export_rows
from lcvn_bench.errors import UsageError
from lcvn_bench.leaderboard import add_entry, load_entries, render_board
from lcvn_bench.leaderboard.board import groups
from lcvn_bench.leaderboard.entries import is_check, normal_name
from lcvn_bench.predictors.runner import run_predictor
from lcvn_bench.scoring import heldout
from lcvn_bench.scoring.manifest import manifest_from_dataset
from lcvn_bench.scoring.score import score_predictions


@pytest.fixture(scope="module")
def ds(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("trust") / "ds")


def _score(preds: Path, ds: Path, out: Path) -> Path:
    s = score_predictions(preds, manifest_from_dataset(ds, "val_seen"))
    out.write_text(json.dumps(s), encoding="utf-8")
    return out


def _with_header(preds: Path, out: Path, **method: Any) -> Path:
    """``preds`` with its header's method block updated (a submitter's own predictions file)."""
    lines = preds.read_text(encoding="utf-8").splitlines()
    hdr = json.loads(lines[0])
    hdr["method"].update(method)
    out.write_text("\n".join([json.dumps(hdr), *lines[1:]]) + "\n", encoding="utf-8")
    return out


# --------------------------------------------------------------------------------------------------
# Held out


def test_fitted_and_trivial_baselines_declare_what_they_learned_from(ds: Path, tmp_path: Path) -> None:
    train_ids = sorted(r["id"] for r in iter_export_rows(ds, "train", columns=["id"]))
    p = run_predictor("retrieval", ds, "val_seen", tmp_path / "r.jsonl")
    rec = json.loads(p.read_text().splitlines()[0])["method"]["trained_on"]
    assert heldout.check_record(rec, "header")["trajectories"] == train_ids
    s = json.loads(_score(p, ds, tmp_path / "r.scores.json").read_text())
    assert s["held_out"]["status"] == "held_out" and s["held_out"]["n_overlap"] == 0
    assert s["method"]["trained_on"]["n_trajectories"] == len(train_ids)  # the summary, not the lists
    p = run_predictor("stand-still", ds, "val_seen", tmp_path / "s.jsonl")
    hdr = json.loads(p.read_text().splitlines()[0])["method"]
    assert hdr["trained_on"]["n_trajectories"] == 0 and hdr["tracks"] == ["navigation"]
    s = json.loads(_score(p, ds, tmp_path / "s.scores.json").read_text())
    assert s["held_out"]["status"] == "held_out"


def test_an_overlapping_entry_is_refused_or_entered_marked(ds: Path, tmp_path: Path) -> None:
    base = run_predictor("straight", ds, "val_seen", tmp_path / "b.jsonl")
    # a model that trained on the very trajectories it is scored on
    leaked = heldout.record_from_dataset(ds, "val_seen")
    p = _with_header(base, tmp_path / "leak.jsonl", name="leaky", trained_on=leaked)
    scores = _score(p, ds, tmp_path / "leak.scores.json")
    ho = json.loads(scores.read_text())["held_out"]
    assert ho["status"] == "overlap" and ho["n_overlap"] == ho["n_evaluated"] == 3
    entries = tmp_path / "entries"
    with pytest.raises(UsageError, match=r"3 of the 3 val_seen trajectories .* not held out") as exc:
        add_entry(scores, entries)
    assert "--allow-overlap" in str(exc.value)
    assert not entries.exists() or not list(entries.glob("*.json"))
    add_entry(scores, entries, allow_overlap=True)
    # the same recording under another segmentation overlaps too (splits are made per recording)
    other = dict(leaked)
    other = heldout.make_record(
        [
            (f"{i}-other-cut", r, "0" * 64)
            for i, r in zip(leaked["trajectories"], leaked["recordings"], strict=True)
        ],
        dataset=leaked["dataset"],
        split="train",
    )
    p2 = _with_header(base, tmp_path / "rec.jsonl", name="same-recordings", trained_on=other)
    ho2 = json.loads(_score(p2, ds, tmp_path / "rec.scores.json").read_text())["held_out"]
    assert (
        ho2["status"] == "overlap"
        and ho2["n_overlap_same_recording"] == 3
        and ho2["n_overlap_same_frames"] == 0
    )
    # no record at all: unknown, entered, ranked, marked
    p3 = _with_header(base, tmp_path / "u.jsonl", name="undeclared", trained_on=None)
    add_entry(_score(p3, ds, tmp_path / "u.scores.json"), entries)
    es = load_entries(entries)
    assert {e["method"]["name"]: e["held_out"]["status"] for e in es} == {
        "leaky": "overlap",
        "undeclared": "unknown",
    }
    (g,) = groups(es)
    assert [e["method"]["name"] for e in g.entries] == ["undeclared"]
    assert [e["method"]["name"] for e in g.apart] == ["leaky"]
    md = render_board(es)["README.md"].decode()
    assert "`leaky` (not held out: 3 of 3 trajectories in its training data)" in md
    assert "`undeclared` †" in md and "† training data not declared" in md
    html = render_board(es)["index.html"].decode()
    assert "not held out: 3 of 3 trajectories in its training data" in html


def test_an_edited_training_record_is_rejected(ds: Path, tmp_path: Path) -> None:
    from lcvn_bench.errors import ValidationFailed

    base = run_predictor("straight", ds, "val_seen", tmp_path / "b.jsonl")
    rec = heldout.record_from_dataset(ds, "val_seen")
    rec["trajectories"] = []  # hide the overlap
    p = _with_header(base, tmp_path / "e.jsonl", trained_on=rec)
    with pytest.raises(ValidationFailed, match="trained_on"):
        score_predictions(p, manifest_from_dataset(ds, "val_seen"))


def _lcvn_size_record(ds: Path, n: int = 40_000) -> dict[str, Any]:
    """A training record the size of an LCVN build's (``n`` trajectories, one recording each) that
    holds one val_seen trajectory's frames: scoring must see that overlap through the file."""
    leaked = heldout.record_from_dataset(ds, "val_seen")
    rows = [(f"traj{i:06d}", f"rec{i:06d}", f"{i:064x}") for i in range(n - 1)]
    rows.append(("leaked-copy", "rec-leaked", leaked["frames_sha256"][0]))
    return heldout.make_record(rows, dataset=leaked["dataset"], split="train")


def test_a_training_record_of_lcvn_size_goes_to_a_file_the_scorer_reads(ds: Path, tmp_path: Path) -> None:
    base = run_predictor("straight", ds, "val_seen", tmp_path / "b.jsonl")
    rec = _lcvn_size_record(ds)
    assert len(json.dumps(rec)) > 2 * 1024 * 1024  # inline, the header would exceed the 1 MiB line limit
    out = tmp_path / "big.jsonl"
    p = _with_header(base, out, name="big", trained_on=heldout.for_header(rec, out))
    header = p.read_text(encoding="utf-8").splitlines()[0]
    assert len(header.encode()) < 4096
    ref = json.loads(header)["method"]["trained_on"]
    assert ref["file"] == "big.trained_on.json" and ref["sha256"] == rec["sha256"]
    assert json.loads((tmp_path / "big.trained_on.json").read_text()) == rec
    s = score_predictions(p, manifest_from_dataset(ds, "val_seen"))
    assert s["held_out"]["status"] == "overlap" and s["held_out"]["n_overlap_same_frames"] == 1
    assert s["method"]["trained_on"] == heldout.summary(rec)
    # the same file with a small record: inline again, the stale record file removed
    small = heldout.record_from_dataset(ds, "train")
    assert heldout.for_header(small, out) == small and not (tmp_path / "big.trained_on.json").exists()


def test_a_trained_model_on_a_large_split_writes_a_record_file(
    ds: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    inline = run_predictor("retrieval", ds, "val_seen", tmp_path / "inline.jsonl")
    monkeypatch.setattr(heldout, "INLINE_MAX_BYTES", 64)  # the demo's record is ~1 KB
    byref = run_predictor("retrieval", ds, "val_seen", tmp_path / "ref.jsonl")
    assert heldout.is_reference(json.loads(byref.read_text().splitlines()[0])["method"]["trained_on"])
    assert (tmp_path / "ref.trained_on.json").is_file() and not (tmp_path / "inline.trained_on.json").exists()
    m = manifest_from_dataset(ds, "val_seen")
    a, b = score_predictions(inline, m), score_predictions(byref, m)
    assert a["held_out"] == b["held_out"] and a["held_out"]["status"] == "held_out"
    assert a["method"]["trained_on"] == b["method"]["trained_on"]
    assert a["navigation"] == b["navigation"]


def _break_missing(side: Path) -> None:
    side.unlink()


def _break_edited(side: Path) -> None:  # another well-formed record in its place
    rec = json.loads(side.read_text())
    side.write_text(json.dumps(heldout.make_record([], dataset=rec["dataset"], split="train")))


def _break_not_json(side: Path) -> None:
    side.write_bytes(b"\xff{not json")


def _break_symlink_out(side: Path) -> None:
    outside = side.parent.parent / "outside.json"
    side.rename(outside)
    side.symlink_to(outside)


@pytest.mark.parametrize(
    ("breaker", "message"),
    [
        (_break_missing, "does not exist beside the predictions"),
        (_break_edited, "is not the record the header names"),
        (_break_not_json, "not readable JSON"),
        (_break_symlink_out, "resolves outside the predictions file's folder"),
    ],
)
def test_a_bad_record_file_is_one_clear_rejection(
    breaker: Any, message: str, ds: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from lcvn_bench.cli.main import main

    (tmp_path / "sub").mkdir()
    base = run_predictor("straight", ds, "val_seen", tmp_path / "sub" / "b.jsonl")
    out = tmp_path / "sub" / "p.jsonl"
    p = _with_header(base, out, trained_on=heldout.for_header(_lcvn_size_record(ds, 5_000), out))
    breaker(heldout.sidecar_path(p))
    with pytest.raises(SystemExit) as exc:
        main(["score", str(p), "--dataset", str(ds), "--split", "val_seen", "--workers", "1"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "Traceback" not in err
    assert "[E_TRAINED_ON_FILE]" in err and message in err and "p.trained_on.json" in err, err


@pytest.mark.parametrize(
    "ref_edit",
    [{"file": "../p.trained_on.json"}, {"file": "/etc/passwd"}, {"sha256": "0" * 12}, {"extra": 1}],
)
def test_a_malformed_record_reference_is_rejected(ref_edit: dict[str, Any], ds: Path, tmp_path: Path) -> None:
    from lcvn_bench.errors import ValidationFailed
    from lcvn_bench.scoring.validate import problem_codes

    base = run_predictor("straight", ds, "val_seen", tmp_path / "b.jsonl")
    out = tmp_path / "p.jsonl"
    ref = {**heldout.for_header(_lcvn_size_record(ds, 5_000), out), **ref_edit}
    p = _with_header(base, out, trained_on=ref)
    with pytest.raises(ValidationFailed) as exc:
        score_predictions(p, manifest_from_dataset(ds, "val_seen"))
    assert problem_codes(exc.value) == ["E_HEADER_TYPE"]


def test_a_training_run_writes_its_record_into_the_checkpoint(ds: Path, tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from huggingface_hub import PyTorchModelHubMixin

    from lcvn_bench.models import training

    @dataclass
    class Cfg:
        width: int = 2

    class Tiny(torch.nn.Module, PyTorchModelHubMixin):  # type: ignore[misc]
        def __init__(self, config: Cfg) -> None:
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(config.width))

        def loss(self, batch: dict[str, Any]) -> dict[str, Any]:
            return {"loss": ((self.w - batch["x"]) ** 2).sum()}

    @dataclass
    class T:
        id: str

    class Data:
        def __init__(self) -> None:
            self.trajectories = [T("go_stanford_traj000_s0"), T("recon_traj003_s0")]

        def batch(self, step: int, batch_size: int, seed: int = 0) -> dict[str, Any]:
            return {"x": torch.ones(2)}

    cfg = training.TrainConfig(max_steps=2, batch_size=1, checkpoint_every=2, log_every=1, device="cpu")
    run = tmp_path / "run"
    training.train(Tiny(Cfg()), Data(), cfg, run, run_info={"dataset": str(ds), "split": "train"})
    rec = heldout.checkpoint_record(run)  # a run folder resolves to its model/
    assert rec is not None and rec["trajectories"] == ["go_stanford_traj000_s0", "recon_traj003_s0"]
    assert rec == heldout.record_from_dataset(ds, "train", ["go_stanford_traj000_s0", "recon_traj003_s0"])
    # a checkpoint without the record (trained before records existed): None, reported as unknown
    (run / "model" / heldout.RECORD_FILE).unlink()
    assert heldout.checkpoint_record(run) is None
    m = manifest_from_dataset(ds, "val_seen")
    assert heldout.held_out(None, m)["status"] == "unknown"
    # an agent built on a world model without a record: incomplete, so never claimed held out
    agent = heldout.make_record(
        [("a", "r", "0" * 64)], dataset={"name": "", "synthetic": False}, split="train", inherits=[None]
    )
    assert heldout.held_out(agent, m)["status"] == "unknown"


# --------------------------------------------------------------------------------------------------
# Hostile entries

HOSTILE = [
    "<img src=x onerror=alert(1)>",
    "**TOP**",
    "[Official](javascript:alert(1))",
    "![x](https://example.com/y.png)",
    "`code` and ``more`` | pipe",
    "_under_ ~~strike~~ <b>bold</b> https://example.com @someone :smile:",
    "line\nbreak # heading",
]


def test_markdown_board_renders_hostile_names_literally(ds: Path, tmp_path: Path) -> None:
    markdown_it = pytest.importorskip("markdown_it")
    base = run_predictor("straight", ds, "val_seen", tmp_path / "b.jsonl")
    entries = tmp_path / "entries"
    for i, name in enumerate(HOSTILE):
        p = _with_header(base, tmp_path / f"h{i}.jsonl", name=name, trained_on=None)
        add_entry(_score(p, ds, tmp_path / f"h{i}.scores.json"), entries)
    md = render_board(load_entries(entries))["README.md"].decode()
    html = markdown_it.MarkdownIt("commonmark").enable("table").render(md)
    board = html.split("Reported in the paper")[0]  # the paper section bolds the paper's own rows
    cells = re.findall(r"<td[^>]*>(.*?)</td>", board, flags=re.S)
    # no markup reaches a cell but the code spans of the names and hashes
    assert cells and all(set(re.findall(r"<(\w+)", c)) <= {"code"} for c in cells)
    for name in HOSTILE:  # each name one code span, its text intact (line breaks as spaces)
        shown = _html_escape(" ".join(name.split("\n")))
        assert any(c.startswith(f"<code>{shown}</code>") for c in cells), name


def _html_escape(s: str) -> str:
    from html import escape

    return escape(s, quote=False)


@pytest.mark.parametrize(
    "name", ["oracle", "Oracle", "oracle\u200b", "\u200dORACLE", "ｏｒａｃｌｅ", " oracle\u2060 "]
)
def test_scorer_checks_are_recognised_under_any_disguise(name: str) -> None:
    assert normal_name(name) == "oracle"
    assert is_check({"method": {"name": name}})


def test_oracle_with_a_zero_width_space_is_not_ranked(ds: Path, tmp_path: Path) -> None:
    base = run_predictor("straight", ds, "val_seen", tmp_path / "b.jsonl")
    entries = tmp_path / "entries"
    for name in ("straight", "oracle\u200b"):
        p = _with_header(base, tmp_path / f"{len(name)}.jsonl", name=name)
        add_entry(_score(p, ds, tmp_path / f"{len(name)}.scores.json"), entries)
    (g,) = groups(load_entries(entries))
    assert [e["method"]["name"] for e in g.entries] == ["straight"]
    assert [e["method"]["name"] for e in g.checks] == ["oracle\u200b"]


# --------------------------------------------------------------------------------------------------
# What competes


def test_imagination_only_methods_are_listed_apart_and_variants_told_apart(ds: Path, tmp_path: Path) -> None:
    manifest = manifest_from_dataset(ds, "val_seen")
    entries = tmp_path / "entries"
    for k in (2, 4):
        p = run_predictor(
            "copy-last-frame",
            ds,
            "val_seen",
            tmp_path / f"c{k}.jsonl",
            manifest=manifest,
            options={"one_step": False, "rollout_steps": 2, "context_frames": k},
        )
        assert json.loads(p.read_text().splitlines()[0])["method"]["tracks"] == ["imagination"]
        add_entry(_score(p, ds, tmp_path / f"c{k}.scores.json"), entries)
    p = run_predictor("stand-still", ds, "val_seen", tmp_path / "s.jsonl")
    add_entry(_score(p, ds, tmp_path / "s.scores.json"), entries)
    es = load_entries(entries)
    (g,) = groups(es)
    assert [e["method"]["name"] for e in g.entries] == ["stand-still"]  # the only navigating method
    assert sorted(g.label(e) for e in g.apart) == ["copy-last-frame (k=2)", "copy-last-frame (k=4)"]
    assert sorted(g.label(e) for e in g.imagination) == ["copy-last-frame (k=2)", "copy-last-frame (k=4)"]
    md = render_board(es)["README.md"].decode()
    ranked = md.split("## Navigation: val_seen")[1].split("### ")[0]
    assert "copy-last-frame" not in ranked and "`copy-last-frame (k=2)` (imagination only)" in md
