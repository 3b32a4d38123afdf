"""The ``lcvn-bench`` command. Each command group lives in its own module with a ``register(app)``
function; modules import heavy packages only inside their commands, so ``--help`` stays fast."""

from __future__ import annotations

import os
import sys

import typer

from lcvn_bench import __version__
from lcvn_bench.cli import (
    annotate,
    baseline,
    build,
    compare,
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
from lcvn_bench.errors import EXIT_INTERRUPTED, EXIT_USAGE, LcvnError

app = typer.Typer(
    name="lcvn-bench",
    help=(
        "Build, annotate, verify and score the LCVN benchmark (language-conditioned visual navigation).\n\n"
        "Typical flow: demo -> build-dataset (ingest -> segment -> annotate -> verify -> split -> export)"
        " -> baseline / your model -> score -> leaderboard.\n\n"
        "Inside (or given) a build work directory, the stage commands find their inputs in its numbered"
        " layout. Exit codes, path rules and --json: docs/cli.md.\n\n"
        "Example: lcvn-bench build-dataset --demo --out work/demo && "
        "lcvn-bench annotate work/demo --style landmark"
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
    compare,
    baseline,
    leaderboard,
    train,
    predict,
):
    _module.register(app)


#: Third-party libraries print their own progress bars and load notes (transformers' "Loading
#: weights" bar, hub download bars), which a log keeps as noise beside the command's own progress:
#: off for every command. Set before any of them is imported (commands import them lazily); a
#: value already in the environment wins, so ``HF_HUB_DISABLE_PROGRESS_BARS=0`` brings them back.
LIBRARY_QUIET = {
    "HF_HUB_DISABLE_PROGRESS_BARS": "1",
    "TRANSFORMERS_VERBOSITY": "error",
    "TRANSFORMERS_NO_ADVISORY_WARNINGS": "1",
    "DIFFUSERS_VERBOSITY": "error",
}


def main(argv: list[str] | None = None) -> None:
    """Entry point: known errors become one line on stderr and their exit code; bugs keep a traceback."""
    from lcvn_bench.cli.common import finish_app, scoped_verbosity

    for key, value in LIBRARY_QUIET.items():
        os.environ.setdefault(key, value)
    command = finish_app(app)
    with scoped_verbosity():
        _run(command, argv)


def _fail(argv: list[str] | None, code: int, message: str, exc: BaseException | None = None) -> None:
    """One line on stderr; with ``--json`` also the error envelope on stdout (the envelope of results,
    with ``result`` null and ``error`` set), so a script reads one document whatever happened."""
    print(f"lcvn-bench: error: {message}", file=sys.stderr)
    args = list(sys.argv[1:] if argv is None else argv)
    if "--json" in args:
        from lcvn_bench.cli.common import emit_json_error

        emit_json_error(_command_name(args), code, exc, message)
    sys.exit(code)


def _command_name(args: list[str]) -> str:
    """The command path ("score", "verify pull") an argument list names."""
    words = [a for a in args if not a.startswith("-")][:2]
    group = app.registered_groups
    if words and any(g.name == words[0] for g in group) and len(words) > 1:
        return " ".join(words)
    return words[0] if words else ""


def _run(command: object, argv: list[str] | None) -> None:
    try:
        rc = command.main(args=argv, prog_name="lcvn-bench", standalone_mode=False)  # type: ignore[attr-defined]
    except LcvnError as exc:
        _fail(argv, exc.exit_code, str(exc), exc)
    except KeyboardInterrupt:
        print("lcvn-bench: interrupted; re-running the same command resumes", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        print("lcvn-bench: aborted", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    except typer.BadParameter as exc:  # a wrong value (a path of the wrong kind): one line naming it
        name = _param_name(exc.param) if exc.param is not None else exc.param_hint or "a value"
        _fail(argv, EXIT_USAGE, f"{name} {exc.message}")
    except typer.TyperException as exc:  # other usage errors: typer prints them with a hint to --help
        show = getattr(exc, "show", None)
        if show is not None:
            show()
        else:
            print(f"lcvn-bench: error: {exc}", file=sys.stderr)
        sys.exit(getattr(exc, "exit_code", EXIT_USAGE))
    if rc == EXIT_INTERRUPTED:  # typer turns Ctrl-C outside a command body into a bare 130
        print("lcvn-bench: interrupted", file=sys.stderr)
    sys.exit(rc if isinstance(rc, int) else 0)


def _param_name(param: object) -> str:
    opts = [o for o in getattr(param, "opts", []) if o.startswith("--")]
    if opts and getattr(param, "param_type_name", "") != "argument":
        return opts[0]
    return str(getattr(param, "metavar", None) or getattr(param, "name", "") or "").upper()


if __name__ == "__main__":  # python -m lcvn_bench.cli.main (torchrun -m lcvn_bench.cli.main train ...)
    main()
