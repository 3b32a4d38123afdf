"""The leaderboard: entries (one JSON per scored submission), the rendered board, the paper's rows."""

from lcvn_bench.leaderboard.entries import add_entry, entry_from_scores, load_entries, validate_entry
from lcvn_bench.leaderboard.render import build_board, render_board, render_markdown, stale_files

__all__ = [
    "add_entry",
    "build_board",
    "entry_from_scores",
    "load_entries",
    "render_board",
    "render_markdown",
    "stale_files",
    "validate_entry",
]
