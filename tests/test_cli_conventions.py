"""CLI-wide rules, checked by walking the CLI's own command table (so a new command cannot escape):
every path parameter declares its kind and refuses the wrong kind in one line, before any work;
every command's help keeps its brackets, has an example and ends with the exit codes of docs/cli.md;
--quiet/--verbose exist everywhere."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from lcvn_bench.cli.common import (
    COMMAND_EXITS,
    DEFAULT_EXITS,
    finish_app,
    is_group,
    is_path_param,
    path_kind_of,
    walk,
)
from lcvn_bench.cli.main import app, main
from lcvn_bench.errors import EXIT_CODES

ROOT = Path(__file__).resolve().parents[1]


def _commands() -> list[tuple[str, object]]:
    return [(path, cmd) for path, cmd in walk(finish_app(app)) if not is_group(cmd)]


def _path_params() -> list[tuple[str, object, object, int]]:
    out = []
    for path, cmd in _commands():
        args = [p for p in cmd.params if p.param_type_name == "argument"]
        for p in cmd.params:
            if is_path_param(p):
                out.append((path, cmd, p, args.index(p) if p in args else -1))
    return out


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    cap = capsys.readouterr()
    return int(exc.value.code or 0), cap.out, cap.err


def test_the_walk_finds_the_commands() -> None:
    names = {p for p, _ in _commands()}
    assert {"annotate", "score", "build-dataset", "verify push", "leaderboard add", "show"} <= names
    params = _path_params()
    assert len(params) > 40  # the walk really reaches the options


@pytest.mark.parametrize(
    "path,param", [(p, par.name) for p, _c, par, _i in _path_params()], ids=lambda v: str(v)
)
def test_every_path_parameter_declares_its_kind(path: str, param: str) -> None:
    cmd = dict(_commands())[path]
    p = next(p for p in cmd.params if p.name == param)
    assert path_kind_of(p) is not None, (
        f"`{path}` {param}: declare it with lcvn_bench.cli.common.path_option/path_argument"
    )


def _wrong(kind: str, tmp: Path) -> list[tuple[Path, str]]:
    """Inputs of the wrong kind for ``kind``, with a word the error must contain."""
    a_file = tmp / "a_file.txt"
    a_file.write_text("x")
    a_dir = tmp / "a_dir"
    a_dir.mkdir(exist_ok=True)
    missing = tmp / "missing"
    below_file = a_file / "child"
    return {
        "file": [(a_dir, "is a folder"), (missing, "does not exist")],
        "dir": [(a_file, "is a file"), (missing, "does not exist")],
        "path": [(missing, "does not exist")],
        "out-file": [(a_dir, "is a folder"), (below_file, "is a file")],
        "out-dir": [(a_file, "is a file"), (below_file, "is a file")],
        "out-path": [(below_file, "is a file")],
        "weights-dir": [(a_file, "is a file")],
        "weights-file": [(a_dir, "is a folder")],
        "input": [(missing, "does not exist"), (a_dir, "")],
    }[kind]


@pytest.mark.parametrize(
    "path,param", [(p, par.name) for p, _c, par, _i in _path_params()], ids=lambda v: str(v)
)
def test_every_path_parameter_refuses_the_wrong_kind_in_one_line(
    path: str, param: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)  # no work directory around: nothing can be found by default
    cmd = dict(_commands())[path]
    args = [p for p in cmd.params if p.param_type_name == "argument"]
    p = next(p for p in cmd.params if p.name == param)
    kind = path_kind_of(p)
    assert kind is not None
    for value, word in _wrong(kind, tmp_path):
        if p in args:
            argv = [*path.split(), *["x"] * args.index(p), str(value)]
            name = str(p.metavar or p.name).upper()
        else:
            name = next(o for o in p.opts if o.startswith("--"))
            argv = [*path.split(), name, str(value)]
        rc, out, err = _run(argv, capsys)
        assert "Traceback" not in err + out, err
        assert rc == 2, (argv, rc, err)
        first = err.strip().splitlines()[0]
        assert first.startswith("lcvn-bench: error:") and str(value) in first, err
        if kind != "input":
            assert len(err.strip().splitlines()) == 1, err
            assert name in first and word in first, err


def test_every_command_help_has_an_example_keeps_brackets_and_lists_exit_codes(
    capsys: pytest.CaptureFixture[str],
) -> None:
    bracket = re.compile(r"\[[a-z_]+\]")
    for path, cmd in walk(finish_app(app)):
        rc, out, _ = _run([*path.split(), "--help"], capsys)
        assert rc == 0
        flat = " ".join(out.split())
        assert "Example" in out, f"`lcvn-bench {path} --help` has no example"
        texts = [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]
        for token in {t for text in texts for t in bracket.findall(text.replace("\\[", "["))}:
            assert token in flat, f"`{path} --help` lost {token}"
        if not is_group(cmd):
            assert "Exit codes:" in flat
            for code in COMMAND_EXITS.get(path, DEFAULT_EXITS):
                assert f" {code} " in flat.split("Exit codes:")[1]
            assert "--quiet" in flat and "--verbose" in flat
            assert "<bool>" not in out and "{" + str(cmd.params[0].name) + "}" not in out


def test_ingest_help_shows_the_config_sections(capsys: pytest.CaptureFixture[str]) -> None:
    _, out, _ = _run(["ingest", "--help"], capsys)
    flat = " ".join(out.split())
    assert "[source]" in flat and "[ingest]" in flat


def test_docs_cli_md_lists_the_exit_code_table() -> None:
    text = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    rows = dict(re.findall(r"^\| `(\d+)` \| (.+?) \|$", text, flags=re.M))
    assert {int(k): v for k, v in rows.items()} == EXIT_CODES
    for path, codes in COMMAND_EXITS.items():
        assert f"`{path}`" in text, f"docs/cli.md does not list the exit codes of `{path}`"
        assert all(f"{c}" in text for c in codes)


def test_unknown_option_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = _run(["score", "--no-such-option"], capsys)
    assert rc == 2 and "no-such-option" in err and "Traceback" not in err


def test_one_spelling_per_option() -> None:
    """-o is --out, -j is --workers, -q/-v are --quiet/--verbose, wherever they appear."""
    pairs = {"-o": "--out", "-j": "--workers", "-q": "--quiet", "-v": "--verbose"}
    for path, cmd in _commands():
        for p in cmd.params:
            for short, long in pairs.items():
                if short in p.opts:
                    assert long in p.opts, f"`{path}`: {short} is {p.opts}"
            if "--workers" in p.opts:
                assert "-j" in p.opts, f"`{path}`: --workers without -j"
        names = {o for p in cmd.params for o in p.opts}
        for old in ("--demo-max-seconds", "--max-duration", "--fixed", "--push"):
            assert old not in names, f"`{path}` still spells {old}"


def test_root_help_has_an_example(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = _run(["--help"], capsys)
    assert rc == 0 and "Example:" in out and "docs/cli.md" in out
