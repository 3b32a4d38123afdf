"""The ``lcvn-bench`` command. Each command group lives in its own module with a ``register(app)``
function; modules import heavy packages only inside their commands, so ``--help`` stays fast."""

from __future__ import annotations

import sys

import typer

from lcvn_bench import __version__
from lcvn_bench.cli import (
    annotate,
    baseline,
    build,
    dataset,
    demo,
    ingest,
    inspect,
    lcvn_folder,
    leaderboard,
    predict,
    score,
    train,
    verify,
)
from lcvn_bench.errors import LcvnError

app = typer.Typer(
    name="lcvn-bench",
    help=(
        "Build, annotate, verify and score the LCVN benchmark (language-conditioned visual navigation).\n\n"
        "Typical flow: demo -> build-dataset (ingest -> segment -> annotate -> verify -> split -> export)"
        " -> baseline / your model -> score -> leaderboard."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"lcvn-bench {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    pass


for _module in (
    demo,
    inspect,
    ingest,
    lcvn_folder,
    annotate,
    verify,
    build,
    dataset,
    score,
    baseline,
    leaderboard,
    train,
    predict,
):
    _module.register(app)


def main(argv: list[str] | None = None) -> None:
    """Entry point: known errors become one line on stderr and their exit code; bugs keep a traceback."""
    try:
        rc = app(args=argv, standalone_mode=False)
    except LcvnError as exc:
        print(f"lcvn-bench: error: {exc}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        print("lcvn-bench: aborted", file=sys.stderr)
        sys.exit(130)
    except typer.TyperException as exc:  # usage errors: typer prints them with a hint to --help
        show = getattr(exc, "show", None)
        if show is not None:
            show()
        else:
            print(f"lcvn-bench: error: {exc.format_message()}", file=sys.stderr)
        sys.exit(exc.exit_code)
    sys.exit(rc if isinstance(rc, int) else 0)
