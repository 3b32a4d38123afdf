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
