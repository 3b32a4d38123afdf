"""The board committed in leaderboard/ is current: its entries are valid and the rendered files are
what ``lcvn-bench leaderboard build`` writes for them (the same check CI runs)."""

from __future__ import annotations

from pathlib import Path

from lcvn_bench.leaderboard import load_entries, stale_files

ROOT = Path(__file__).resolve().parents[1] / "leaderboard"


def test_committed_board_is_current() -> None:
    load_entries(ROOT / "entries")  # every committed entry validates
    assert stale_files(ROOT / "entries", ROOT) == [], "run `lcvn-bench leaderboard build`"
    assert (ROOT / "RULES.md").is_file()


def test_training_scale_demo_board_is_current_and_synthetic() -> None:
    """leaderboard/demo-train: the model entries on the training-scale demo, a board of their own."""
    board = ROOT / "demo-train"
    entries = load_entries(board / "entries")
    assert entries and all(e["dataset"]["synthetic"] for e in entries)
    fix = "lcvn-bench leaderboard build --entries leaderboard/demo-train/entries --out leaderboard/demo-train"
    assert stale_files(board / "entries", board) == [], f"run `{fix}`"
    assert "synthetic demo data" in (board / "README.md").read_text(encoding="utf-8")
