"""CLI-wide conventions every command follows (docs/cli.md, "Adding a command").

- Path options: ``path_option(kind, ...)`` / ``path_argument(kind, ...)`` check the path's kind while
  the command line is parsed, before any work, and a wrong kind is one line naming the option
  (tests/test_cli_conventions.py walks every command's options and feeds each the wrong kind).
- Exit codes: one table (``lcvn_bench.errors.EXIT_CODES``); each command's ``--help`` ends with the
  codes it can return (``COMMAND_EXITS``, filled in by ``finish_app``).
- ``--quiet`` / ``--verbose`` on every command (added by ``finish_app``); ``--json`` where a script
  parses the output (``emit_json``, schema ``lcvn-bench/1``).
- Help text: Rich markup is escaped everywhere, so ``[source]`` or ``[ingest]`` print as written.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from lcvn_bench.errors import EXIT_PARTIAL, UsageError

if TYPE_CHECKING:
    from lcvn_bench.builder.workdir import WorkDir

# ----------------------------------------------------------------------------------------------------
# Path options

PATH_KINDS: dict[str, str] = {
    "file": "an existing file",
    "dir": "an existing folder",
    "path": "an existing file or folder",
    "out-file": "a file to write",
    "out-dir": "a folder to write into",
    "out-path": "a file or a folder to write",
    # a folder / file where one exists; a missing one is the command's to report (model weights:
    # the scorer skips the metric, or exits 3 with --strict-weights)
    "weights-dir": "a folder (when it exists)",
    "weights-file": "a file (when it exists)",
    # checked by the command itself, with the stable error codes of its input format (score's
    # PREDICTIONS: E_FILE_MISSING, E_FILE_UNREADABLE, ...)
    "input": "an input file the command validates itself",
}


def path_problem(path: Path, kind: str) -> str | None:
    """Why ``path`` cannot serve as ``kind`` (one of PATH_KINDS), or None when it can."""
    if kind not in PATH_KINDS:
        raise ValueError(f"unknown path kind {kind!r}")
    if kind == "input":
        return None
    if kind == "weights-dir":
        return "is a file; expected a folder" if path.exists() and not path.is_dir() else None
    if kind == "weights-file":
        return "is a folder; expected a file" if path.is_dir() else None
    if kind in ("file", "dir", "path"):
        if not path.exists():
            return f"does not exist (expected {PATH_KINDS[kind]})"
        if kind == "file" and path.is_dir():
            return "is a folder; expected a file"
        if kind == "dir" and not path.is_dir():
            return "is a file; expected a folder"
        return None
    if kind == "out-file" and path.is_dir():
        return "is a folder; expected the name of a file to write"
    if kind == "out-dir" and path.exists() and not path.is_dir():
        return "is a file; expected a folder to write into"
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                return f"cannot be created: {parent} is a file, not a folder"
            break
    return None


def check_path(path: Path, kind: str, option: str, *, hint: str | None = None) -> Path:
    """The same check for a path a command resolves itself (a default, or one that depends on
    another option): raises a UsageError naming ``option``."""
    why = path_problem(path, kind)
    if why:
        raise UsageError(f"{option} {path}: {why}", hint=hint)
    return path


class PathKind:
    """The parser of a path option (str -> Path) that also records the option's kind on the click
    parameter (``param.type.func.kind``), for ``_check_kind`` and for the tests."""

    def __init__(self, kind: str) -> None:
        if kind not in PATH_KINDS:
            raise ValueError(f"unknown path kind {kind!r}")
        self.kind = kind
        self.__name__ = kind  # click names the type after the parser function

    def __call__(self, value: str | Path) -> Path:
        return Path(value)


def _check_kind(ctx: typer.Context, param: Any, value: Any) -> Any:
    """Parse-time check of a path option (before the command does any work)."""
    kind = path_kind_of(param)
    if value is None or kind is None or ctx.resilient_parsing:
        return value
    for v in value if isinstance(value, (list, tuple)) else [value]:
        if str(v).startswith("--"):
            # `--torch-home $TORCH_HOME --dreamsim-cache D` with the variable unset: the shell drops
            # the empty word and the next option becomes this option's value
            raise typer.BadParameter(
                f"got the option '{v}' as its path (was a shell variable empty or unset?); "
                f"give a path, or leave {param.opts[0]} out",
                ctx=ctx,
                param=param,
            )
        why = path_problem(Path(v), kind)
        if why:
            raise typer.BadParameter(f"{v}: {why}", ctx=ctx, param=param)
    return value


def path_option(kind: str, default: Any, *names: str, help: str, **kw: Any) -> Any:
    """``typer.Option`` for a path of ``kind`` (see PATH_KINDS)."""
    metavar = kw.pop("metavar", {"dir": "DIR", "file": "FILE"}.get(kind.rpartition("-")[2], "PATH"))
    return typer.Option(
        default, *names, help=help, parser=PathKind(kind), callback=_check_kind, metavar=metavar, **kw
    )


def path_argument(kind: str, default: Any, *, help: str, metavar: str, **kw: Any) -> Any:
    """``typer.Argument`` for a path of ``kind`` (see PATH_KINDS)."""
    return typer.Argument(
        default, help=help, parser=PathKind(kind), callback=_check_kind, metavar=metavar, **kw
    )


def path_kind_of(param: Any) -> str | None:
    """The declared kind of a path parameter (None for a parameter that is not declared as one)."""
    desc = getattr(param, "type_descriptor", None)
    info = getattr(desc, "parameter_info", None)
    func = getattr(info, "parser", None) or getattr(getattr(param, "type", None), "func", None)
    return func.kind if isinstance(func, PathKind) else None


def is_path_param(param: Any) -> bool:
    """Whether ``param`` takes a filesystem path (its annotation is Path, or list[Path])."""
    from typing import get_args

    ann = getattr(getattr(param, "type_descriptor", None), "annotation", None)
    return ann is Path or Path in get_args(ann)


# ----------------------------------------------------------------------------------------------------
# Build work directories: the numbered layout (01_trajectories, 02_segments, ...) gives the defaults


def parse_key_values(pairs: list[str], option: str, example: str) -> list[tuple[str, str]]:
    """``KEY=VALUE`` strings of a repeatable option, in order, as (key, value); one line naming the
    option and an example for a malformed one."""
    from lcvn_bench.errors import UsageError

    out = []
    for p in pairs:
        key, sep, val = p.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"{option} {p!r} is not KEY=VALUE", hint=f"e.g. {option} {example}")
        out.append((key.strip(), val))
    return out


def parse_options(pairs: list[str], example: str) -> dict[str, str]:
    """``--option KEY=VALUE`` values as a dict (keys with ``-`` read as ``_``, values stripped)."""
    return {k.replace("-", "_"): v.strip() for k, v in parse_key_values(pairs, "--option", example)}


WORKDIR_HELP = "a build work directory (default: the current folder or the one it lies in)"


def workdir_of(target: Path | None) -> WorkDir | None:
    """The work directory ``target`` (default: the current folder) is or lies in, or None."""
    from lcvn_bench.builder.workdir import find_workdir

    return find_workdir(target if target is not None else Path.cwd())


def store_and_layout(target: Path | None) -> tuple[Path, WorkDir | None]:
    """The trajectory store a stage command reads, and the work directory whose layout gives its
    other defaults: ``target`` a work directory (or None inside one) -> its 01_trajectories and
    itself; ``target`` the 01_trajectories of a work directory -> the same; any other store -> that
    store and no layout (its other paths must be given)."""
    wd = workdir_of(target)
    if target is None or (wd is not None and target.absolute() == wd.root):
        if wd is None:
            raise UsageError(
                "no STORE given and the current folder is not a build work directory",
                hint="pass a work directory (e.g. work/demo) or a trajectory store (01_trajectories/)",
            )
        store = check_path(wd.trajectories, "path", "STORE", hint=f"run `lcvn-bench ingest` into {wd.root}")
        return store, wd
    if wd is not None and target.absolute() == wd.trajectories:
        return target, wd
    return target, None


def dataset_and_layout(dataset: Path | None) -> tuple[Path, WorkDir | None]:
    """The exported dataset folder a command reads and the work directory around it: ``dataset`` a
    work directory (or None inside one) -> its 06_dataset; a dataset folder -> itself."""
    from lcvn_bench.builder.workdir import is_workdir

    wd = workdir_of(dataset)
    if dataset is None or is_workdir(dataset):
        if wd is None:
            raise UsageError(
                "--dataset is needed: the current folder is not a build work directory",
                hint="pass --dataset DIR (an exported 06_dataset, or a work directory)",
            )
        return check_path(wd.dataset, "dir", "--dataset", hint=f"run `lcvn-bench export {wd.root}`"), wd
    return dataset, wd


def from_workdir(
    value: Path | None, wd: WorkDir | None, attr: str, option: str, kind: str, made_by: str = ""
) -> Path:
    """``value`` when given, else the work directory's path ``attr`` (checked as ``kind``; ``made_by``
    names the command that makes it when it is missing)."""
    if value is not None:
        return value
    if wd is None:
        raise UsageError(
            f"{option} is needed: no build work directory was given or found around the current folder",
            hint=f"pass {option}, or a work directory such as work/demo",
        )
    path = getattr(wd, attr)
    return check_path(path, kind, option, hint=f"make it with `{made_by}`" if made_by else None)


# ----------------------------------------------------------------------------------------------------
# Exit codes

DEFAULT_EXITS = (0, 1, 2, 3, 130)
PARTIAL_EXITS = (*DEFAULT_EXITS[:4], EXIT_PARTIAL, 130)
COMMAND_EXITS: dict[str, tuple[int, ...]] = {
    "ingest": PARTIAL_EXITS,
    "inspect": PARTIAL_EXITS,
    "import-lcvn": PARTIAL_EXITS,
    "build-dataset": PARTIAL_EXITS,
    "segment": PARTIAL_EXITS,
    "landmarks": PARTIAL_EXITS,
    "annotate": PARTIAL_EXITS,
    "verify pull": PARTIAL_EXITS,
    "leaderboard check": (0, 1, 2, 130),
}
EXIT_SHORT = {
    0: "success",
    1: "internal error (a bug)",
    2: "usage or input error",
    3: "environment problem (package, weights, server, token)",
    4: "partly done (failures listed)",
    130: "interrupted (a re-run resumes)",
}
EXIT_NOTES: dict[str, dict[int, str]] = {
    "leaderboard check": {1: "the board is stale (run `lcvn-bench leaderboard build`)"},
    "score": {2: "usage error or predictions rejected (every problem listed)"},
}


def exit_epilog(command: str) -> str:
    """The ``--help`` epilogue of ``command``: the exit codes it can return."""
    notes = EXIT_NOTES.get(command, {})
    codes = COMMAND_EXITS.get(command, DEFAULT_EXITS)
    parts = [f"{c} {notes.get(c, EXIT_SHORT[c])}" for c in codes]
    return "Exit codes: " + "; ".join(parts) + " (docs/cli.md)."


# ----------------------------------------------------------------------------------------------------
# Verbosity and machine-readable output

VERBOSITY_ENV = "LCVN_BENCH_VERBOSITY"  # -1 quiet, 0 normal, 1 verbose (set by --quiet / --verbose)


def verbosity() -> int:
    try:
        return int(os.environ.get(VERBOSITY_ENV, "0"))
    except ValueError:
        return 0


def say(text: str, *, err: bool = False) -> None:
    """Print a normal (non-essential) line: silenced by --quiet. Results a user asked for (a JSON
    document, a path printed on purpose) and errors always print."""
    if verbosity() >= 0:
        typer.echo(text, err=err)


def detail(text: str) -> None:
    """Print a --verbose line (on stderr)."""
    if verbosity() > 0:
        typer.echo(text, err=True)


JSON_SCHEMA = "lcvn-bench/1"


def emit_json(command: str, result: Any, exit_code: int = 0) -> None:
    """Print the one JSON document of ``--json``: ``{"schema", "command", "exit_code", "result"}``.
    ``schema`` changes only when a key is removed or changes meaning (docs/cli.md)."""
    doc = {"schema": JSON_SCHEMA, "command": command, "exit_code": exit_code, "result": result, "error": None}
    typer.echo(json.dumps(doc, indent=2, sort_keys=True, default=str))


def emit_json_error(command: str, exit_code: int, exc: BaseException | None, message: str) -> None:
    """The ``--json`` document of a failed command: the same envelope, ``result`` null and
    ``error`` {message, hint, kind[, problems]} (a rejected input lists every problem)."""
    error: dict[str, Any] = {
        "message": getattr(exc, "message", message) if exc is not None else message,
        "hint": getattr(exc, "hint", None),
        "kind": type(exc).__name__ if exc is not None else "UsageError",
    }
    problems = getattr(exc, "problems", None)
    if problems is not None:
        from dataclasses import asdict

        error["problems"] = [asdict(p) for p in problems]
        error["total"] = getattr(exc, "total", len(problems))
    doc = {"schema": JSON_SCHEMA, "command": command, "exit_code": exit_code, "result": None, "error": error}
    typer.echo(json.dumps(doc, indent=2, sort_keys=True, default=str))


JSON_OPT_HELP = "Print one JSON document (schema lcvn-bench/1, see docs/cli.md) instead of text."


@contextmanager
def scoped_verbosity() -> Iterator[None]:
    """--quiet/--verbose last for one command (tests run many in one process)."""
    saved = {k: os.environ.get(k) for k in (VERBOSITY_ENV, "LCVN_BENCH_PROGRESS")}
    os.environ.pop(VERBOSITY_ENV, None)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _set_verbosity(ctx: typer.Context, param: Any, value: bool) -> None:
    if value and not ctx.resilient_parsing:
        level = -1 if param.name == "quiet" else 1
        os.environ[VERBOSITY_ENV] = str(level)
        if level < 0:
            os.environ.setdefault("LCVN_BENCH_PROGRESS", "0")


def _common_options() -> list[Any]:
    """--quiet and --verbose, made by typer itself so they render like every other option."""
    holder = typer.Typer(add_completion=False)

    @holder.command()
    def _holder(
        quiet: bool = typer.Option(
            False,
            "--quiet",
            "-q",
            is_eager=True,
            expose_value=False,
            callback=_set_verbosity,
            help="Print only results and errors (no progress bars, no summaries).",
        ),
        verbose: bool = typer.Option(
            False,
            "--verbose",
            "-v",
            is_eager=True,
            expose_value=False,
            callback=_set_verbosity,
            help="Also print details (per-item notes, resolved paths) on stderr.",
        ),
    ) -> None:
        pass

    return list(typer.main.get_command(holder).params)


# ----------------------------------------------------------------------------------------------------
# The finishing pass over the whole command tree


def is_group(cmd: Any) -> bool:
    return isinstance(getattr(cmd, "commands", None), dict)


def walk(group: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """Every command and sub-command as ("verify push", command); groups themselves included."""
    if is_group(group):
        for name, cmd in sorted(group.commands.items()):
            path = f"{prefix} {name}".strip()
            yield path, cmd
            yield from walk(cmd, path)


def escape_markup(text: str | None) -> str | None:
    """Help text as written: Rich would read ``[source]`` as a style tag and drop it."""
    if not text:
        return text
    try:
        from rich.markup import escape
    except ImportError:  # without rich, typer prints help as plain text
        return text
    return escape(text)


def reflow(text: str | None) -> str | None:
    """Join the hard-wrapped lines of each prose paragraph (the terminal wraps them again); example
    paragraphs and indented lines keep their lines."""
    if not text:
        return text
    import inspect

    paragraphs = inspect.cleandoc(text).split("\n\n")
    out = []
    for para in paragraphs:
        lines = para.splitlines()
        keep = para.lstrip().startswith("Example") or any(line[:1].isspace() for line in lines[1:])
        out.append(para if keep else " ".join(line.strip() for line in lines))
    return "\n\n".join(out)


_TYPE_NAMES = {"str": "TEXT", "int": "INTEGER", "float": "FLOAT", "path": "PATH", "bool": "BOOLEAN"}


def _click_style(param: Any) -> None:
    """Render ``param`` as click does: ``STORE`` in the usage line, ``PATH``/``TEXT`` metavars, no
    metavar on flags."""
    cls = type(param)
    if getattr(cls, "_lcvn_styled", False):
        return

    def display_type_rich(self: Any, ctx: typer.Context) -> str | None:
        if getattr(self, "is_flag", False):
            return None
        if self.metavar is not None and self.param_type_name == "option":
            return str(self.metavar)
        label = cls.display_type(self, ctx).strip("<>")
        if label.startswith("list[") and label.endswith("]"):
            label = label[5:-1]
        return _TYPE_NAMES.get(label, label.upper())

    def usage_name(self: Any) -> str:
        name = str(self.metavar or self.name).upper()
        if not self.required:
            name = f"[{name}]"
        return name + ("..." if self.nargs != 1 else "")

    attrs: dict[str, Any] = {"_lcvn_styled": True, "display_type_rich": display_type_rich}
    if hasattr(cls, "_usage_display_name"):
        attrs["_usage_display_name"] = usage_name
    if param.param_type_name == "argument" and param.metavar is None:
        param.metavar = str(param.name).upper()
    param.__class__ = type(cls.__name__, (cls,), attrs)


def finish_app(app: typer.Typer) -> Any:
    """Build the click command of ``app`` with the CLI-wide conventions applied to every command:
    help text reflowed and escaped, click-style metavars, the exit-code epilogue, --quiet/--verbose."""
    group = typer.main.get_command(app)
    for path, cmd in walk(group):
        cmd.help = escape_markup(reflow(cmd.help))
        cmd.short_help = escape_markup(cmd.short_help)
        if not is_group(cmd):
            names = {n for p in cmd.params for n in p.opts}
            cmd.params += [o for o in _common_options() if not set(o.opts) & names]
            cmd.epilog = escape_markup(exit_epilog(path))
        _style_help_option(cmd)
        for p in cmd.params:
            if getattr(p, "help", None):
                p.help = escape_markup(p.help)
            _click_style(p)
    group.help = escape_markup(reflow(group.help))
    _style_help_option(group)
    for p in group.params:
        _click_style(p)
    return group


def _style_help_option(cmd: Any) -> None:
    original = cmd.get_help_option

    def get_help_option(ctx: typer.Context) -> Any | None:
        option = original(ctx)
        if option is not None:
            _click_style(option)
        return option

    cmd.get_help_option = get_help_option


def partial_exit(failed: int) -> int:
    """The exit code of a command that wrote what it could: 0, or EXIT_PARTIAL when items failed."""
    return EXIT_PARTIAL if failed else 0
