"""CLI: ``leaderboard add|build|check`` (entries -> the rendered board)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from lcvn_bench.cli.common import JSON_OPT_HELP, emit_json, path_argument, path_option, say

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
    scores: Path = path_argument(
        "file", ..., metavar="SCORES", help="<stem>.scores.json written by `lcvn-bench score`."
    ),
    entries: Path = path_option("out-dir", DEFAULT_ENTRIES, "--entries", help="Entries directory."),
    predictions: Path | None = path_option(
        "file", None, "--predictions", help="The scored predictions.jsonl: checked against the scores' hash."
    ),
    exist_ok: bool = typer.Option(
        False, "--exist-ok", help="Succeed without change when this exact submission is already entered."
    ),
    allow_overlap: bool = typer.Option(
        False,
        "--allow-overlap",
        help="Enter a submission whose evaluation trajectories are in its training data, marked on the "
        "board as not held out (refused without this).",
    ),
    as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
) -> None:
    """Validate a scores.json and add it as an entry (known protocol hash, no duplicate submission,
    evaluation data held out from the method's training data).

    Example: lcvn-bench leaderboard add preds/straight.scores.json --entries leaderboard/entries
    """
    from lcvn_bench.leaderboard.entries import add_entry

    path = add_entry(
        scores, entries, predictions_path=predictions, exist_ok=exist_ok, allow_overlap=allow_overlap
    )
    if as_json:
        emit_json("leaderboard add", {"entry": str(path)})
    else:
        typer.echo(f"entry {path}")


@board.command("build")
def build(
    entries: Path = path_option("dir", DEFAULT_ENTRIES, "--entries", help="Entries directory."),
    out: Path = path_option(
        "out-dir", DEFAULT_OUT, "--out", "-o", help="Board directory (README.md, index.html, paper/)."
    ),
    as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
) -> None:
    """Render the board (markdown, self-contained HTML, the paper's rows) from the entries.

    Example: lcvn-bench leaderboard build --entries leaderboard/entries --out leaderboard
    """
    from lcvn_bench.leaderboard.render import build_board

    written = [str(p) for p in build_board(entries, out)]
    if as_json:
        emit_json("leaderboard build", {"written": written})
    for path in [] if as_json else written:
        say(f"wrote {path}")


@board.command("check")
def check(
    entries: Path = path_option("dir", DEFAULT_ENTRIES, "--entries", help="Entries directory."),
    out: Path = path_option("out-dir", DEFAULT_OUT, "--out", "-o", help="Board directory to check."),
    as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
) -> int:
    """Exit 1 when the rendered board is missing or stale relative to the entries (for CI).

    Example: lcvn-bench leaderboard check
    """
    from lcvn_bench.leaderboard.render import stale_files

    stale = stale_files(entries, out)
    if as_json:
        emit_json("leaderboard check", {"stale": list(stale), "board": str(out)}, 1 if stale else 0)
        return 1 if stale else 0
    if stale:
        print(
            f"lcvn-bench: error: leaderboard is stale ({', '.join(stale)} in {out}); "
            "run `lcvn-bench leaderboard build`",
            file=sys.stderr,
        )
        return 1
    say(f"leaderboard in {out} is up to date")
    return 0


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""
    app.add_typer(board, name="leaderboard")
