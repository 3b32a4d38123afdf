"""CLI: ``leaderboard add|build|check`` (entries -> the rendered board)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

DEFAULT_ENTRIES = Path("leaderboard/entries")
DEFAULT_OUT = Path("leaderboard")

board = typer.Typer(
    name="leaderboard",
    help="Leaderboard entries and the rendered board (README.md, index.html).\n\n"
    "Example: lcvn-bench leaderboard add scores.json && lcvn-bench leaderboard build",
    no_args_is_help=True,
)


@board.command("add")
def add(
    scores: Path = typer.Argument(..., help="scores.json written by `lcvn-bench score`."),
    entries: Path = typer.Option(DEFAULT_ENTRIES, "--entries", help="Entries directory."),
    predictions: Path | None = typer.Option(
        None, "--predictions", help="The scored predictions.jsonl: checked against the scores' hash."
    ),
    exist_ok: bool = typer.Option(
        False, "--exist-ok", help="Succeed without change when this exact submission is already entered."
    ),
) -> None:
    """Validate a scores.json and add it as an entry (known protocol hash, no duplicate submission).

    Example: lcvn-bench leaderboard add preds/straight.scores.json --entries leaderboard/entries
    """
    from lcvn_bench.leaderboard.entries import add_entry

    path = add_entry(scores, entries, predictions_path=predictions, exist_ok=exist_ok)
    typer.echo(f"entry {path}")


@board.command("build")
def build(
    entries: Path = typer.Option(DEFAULT_ENTRIES, "--entries", help="Entries directory."),
    out: Path = typer.Option(DEFAULT_OUT, "--out", help="Board directory (README.md, index.html, paper/)."),
) -> None:
    """Render the board (markdown, self-contained HTML, the paper's rows) from the entries.

    Example: lcvn-bench leaderboard build --entries leaderboard/entries --out leaderboard
    """
    from lcvn_bench.leaderboard.render import build_board

    for path in build_board(entries, out):
        typer.echo(f"wrote {path}")


@board.command("check")
def check(
    entries: Path = typer.Option(DEFAULT_ENTRIES, "--entries", help="Entries directory."),
    out: Path = typer.Option(DEFAULT_OUT, "--out", help="Board directory to check."),
) -> int:
    """Exit 1 when the rendered board is missing or stale relative to the entries (for CI).

    Example: lcvn-bench leaderboard check
    """
    from lcvn_bench.leaderboard.render import stale_files

    stale = stale_files(entries, out)
    if stale:
        print(
            f"lcvn-bench: error: leaderboard is stale ({', '.join(stale)} in {out}); "
            "run `lcvn-bench leaderboard build`",
            file=sys.stderr,
        )
        return 1
    typer.echo(f"leaderboard in {out} is up to date")
    return 0


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""
    app.add_typer(board, name="leaderboard")
