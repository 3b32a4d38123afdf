"""Docs that run: every `lcvn-bench` and `make` example of README.md and docs/*.md, in the order a
reader meets them, against one default demo build (what the docs' `work/demo` is).

Each example is either executed (in a scratch folder laid out as the docs assume: `work/demo` the
build, `work/` a work directory of its own, `demo/raw` and `out/` pointing into the build), or, where
it needs what a test machine has not (a GPU, the Hub, a Label Studio server, minutes of training, a
placeholder such as DIR or W/), checked against the command's own option table; `push` examples run
with their offline stand-in, `--dry-run`. A renamed option, a dropped command, a wrong path or an
exit code other than the documented one fails. The count of each kind is in the last test's output.

Exit codes stated in prose (docs and every command's help) are checked against the one table
(lcvn_bench/errors.py, docs/cli.md) by test_docs_drift-style rules at the end of this module.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from lcvn_bench.cli.common import COMMAND_EXITS, finish_app, is_group, walk
from lcvn_bench.cli.main import app, main
from lcvn_bench.errors import EXIT_CODES

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL_LANGS = ("", "bash", "sh", "shell", "console")
EXAMPLE = re.compile(
    r"^(?:cd (?P<cd>\S+) && )?(?P<env>(?:[A-Z_]+=\S+ )*)(?:\.venv/bin/)?(?P<tool>lcvn-bench|make) "
)

#: Placeholders a reader replaces: upper-case words (DIR, NAME), elided parts, option synopses.
PLACEHOLDER = re.compile(
    r"^(?:[A-Z][A-Z_]+(?:=.*)?|.*\.\.\..*|\[.*|.*\]|<.*|.*>|/data/.*|/path/to/.*|~/.*|bags/|myrobot\.toml)$"
)
#: Paths the docs use for "your work directory" where the demo build stands in.
SUBSTITUTE = {"W/": "work/demo/", "preds/predictions.jsonl": "runs/straight.jsonl", "~/.hf": "hf-token"}
#: Why an example is checked, not run: what it needs that a test machine lacks.
NOT_RUN = (
    (re.compile(r"--backend (qwen|openai)|--segment-backend (qwen|openai)"), "a VLM (GPU or server)"),
    (re.compile(r"^verify (push|pull)\b"), "a Label Studio server"),
    (re.compile(r"^train\b"), "minutes of training"),
    (re.compile(r"--checkpoint runs/"), "a checkpoint trained by the example before"),
    (re.compile(r"^demo .*(--scale|--routes)"), "a minute of demo-world writing"),
    (re.compile(r"^build-dataset .*(--raw|--routes)"), "a raw tree / minutes of building"),
    (re.compile(r"^build-dataset .*--out /"), "a second full build elsewhere"),
    (re.compile(r"^make test\b"), "the whole suite"),
    (re.compile(r"^verify import "), "a Label Studio project export (JSON) of a real review"),
    (re.compile(r"^score predictions\.jsonl"), "the predictions of the synopsis above it"),
    (re.compile(r"^score preds/"), "the predictions of a trained model above"),
    (re.compile(r"preds/wm\.jsonl"), "the predictions of the trained model above"),
    (re.compile(r"--manifest test\.manifest\.json"), "the maintainers' private test manifest"),
)
#: Examples that are CPU-minutes here (model inference, image metrics over every frame): executed
#: only with LCVN_BENCH_DOCS_HEAVY=1 (the CI's full tier), option-checked otherwise.
HEAVY = (
    re.compile(r"^predict "),
    re.compile(r"^score (U\.jsonl|runs/copy\.jsonl)"),
    re.compile(r"^baseline (retrieval|copy-last-frame) "),
    re.compile(r"^demo work/"),  # a whole default demo world (the build above wrote one already)
)
HEAVY_ENV = "LCVN_BENCH_DOCS_HEAVY"
#: Documented exit codes other than 0 (the demo world holds two broken recordings: docs/demo.md).
EXPECTED_EXIT = (
    (re.compile(r"^build-dataset --demo\b"), 4),
    (re.compile(r"^ingest demo/raw\b"), 4),
    (re.compile(r"^make demo\b"), 0),
)


@dataclass
class Example:
    doc: str
    line: int
    text: str  # as written, continuations joined, comment removed
    tool: str
    argv: list[str]
    env: dict[str, str]
    cd: str | None


def _substitute(word: str) -> str:
    return next((v + word[len(k) :] for k, v in SUBSTITUTE.items() if word.startswith(k)), word)


def _shell_blocks(text: str) -> list[tuple[int, list[str]]]:
    """(first line number, lines) of each fenced shell block (``` or ```bash/sh/shell/console)."""
    blocks, cur, start, lang = [], None, 0, None
    for n, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            if cur is None:
                cur, start, lang = [], n + 1, line.strip()[3:].strip()
            else:
                if lang in SHELL_LANGS:
                    blocks.append((start, cur))
                cur = None
        elif cur is not None:
            cur.append(line)
    return blocks


def _examples() -> list[Example]:
    out = []
    for doc in DOCS:
        for first, lines in _shell_blocks(doc.read_text(encoding="utf-8")):
            i = 0
            while i < len(lines):
                start, cmd = i, lines[i]
                while cmd.rstrip().endswith("\\") and i + 1 < len(lines):
                    i += 1
                    cmd = cmd.rstrip()[:-1] + " " + lines[i].strip()
                i += 1
                em = EXAMPLE.match(cmd.strip() + " ")
                if not em:
                    continue
                words = shlex.split(cmd.strip()[em.end() - 1 :], comments=True)
                text_as_written = " ".join(words)
                words = [_substitute(w) for w in words]
                env = dict(kv.split("=", 1) for kv in em["env"].split())
                out.append(
                    Example(
                        str(doc.relative_to(ROOT)),
                        first + start,
                        text_as_written,
                        em["tool"],
                        words,
                        env,
                        em["cd"],
                    )
                )
    return out


EXAMPLES = _examples()


def _commands() -> dict[str, object]:
    return {path: cmd for path, cmd in walk(finish_app(app)) if not is_group(cmd)}


COMMANDS = _commands()


def _command_of(argv: list[str]) -> tuple[str, object]:
    for n in (2, 1):
        path = " ".join(argv[:n])
        if path in COMMANDS:
            return path, COMMANDS[path]
    raise AssertionError(f"no such command: lcvn-bench {' '.join(argv[:2])}")


def check_options(ex: Example) -> str:
    """The command exists and takes every option the example gives it."""
    path, cmd = _command_of(ex.argv)
    known = {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)}
    unknown = [w.split("=")[0] for w in ex.argv if w.startswith("-") and w.split("=")[0] not in known]
    assert not unknown, f"lcvn-bench {path} has no option {unknown}"
    return path


def _why_not_run(ex: Example) -> str | None:
    line = " ".join(ex.argv)
    for pat, why in NOT_RUN:
        if pat.search(line if ex.tool == "lcvn-bench" else f"make {line}"):
            return why
    if any(PLACEHOLDER.match(w) for w in ex.argv):
        return "a placeholder to fill in"
    if ex.tool == "lcvn-bench" and any(p.search(line) for p in HEAVY) and not os.environ.get(HEAVY_ENV):
        return f"CPU-minutes; {HEAVY_ENV}=1 runs it"
    return None


def _expected_exit(line: str) -> int:
    return next((code for pat, code in EXPECTED_EXIT if pat.search(line)), 0)


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The folder the docs' examples run in: `work/demo` a default demo build, as `make demo` makes."""
    from lcvn_bench.builder.pipeline import run_build
    from lcvn_bench.builder.stages import BuildConfig

    root = tmp_path_factory.mktemp("docs")
    demo = root / "work" / "demo"
    report = run_build(BuildConfig(out=str(demo), demo=True))
    BUILD_COUNTS.update({st.name: st.counts for st in report.stages})
    # `work/` as a work directory of its own (docs/annotation.md, docs/ingestion.md): a copy of the
    # build's outputs, so an example that rewrites them never touches work/demo
    for top in demo.iterdir():
        if top.name not in ("00_raw", ".lock"):
            (shutil.copytree if top.is_dir() else shutil.copy2)(top, root / "work" / top.name)
    (root / "hf-token").write_text("hf_docsExampleNotARealToken\n")  # read by no --dry-run
    (root / "demo").symlink_to(demo / "00_raw")  # `demo/raw` of docs/ingestion.md
    (root / "out").symlink_to(demo)  # `out/06_dataset` of docs/protocol.md
    (root / "runs").mkdir()
    (root / "Makefile").symlink_to(ROOT / "Makefile")
    return root


RESULTS: dict[str, list[str]] = {"executed": [], "checked": [], "stand-in": []}
BUILD_COUNTS: dict[str, dict] = {}  # stage -> counts of the sandbox's demo build, before any example


@pytest.mark.slow
def test_the_docs_figures_of_the_demo_build_are_the_builds(sandbox: Path) -> None:
    """Counts the docs quote from a default demo build are the build's own (timings are measured and
    dated where they stand; counts do not depend on the machine, so a stale one is drift)."""
    ing, seg = BUILD_COUNTS["ingest"], BUILD_COUNTS["segment"]
    building = (ROOT / "docs" / "building-the-dataset.md").read_text()
    table = {
        m[1]: int(m[2])
        for m in re.finditer(r"^\| (\w+) \| [\d.]+ \| (\d+) \|", building, re.M)
        if m[1] in BUILD_COUNTS
    }
    # the demo stage's items are the recordings it wrote, which ingest reads back
    want = {name: ing["recordings"] if name == "demo" else BUILD_COUNTS[name]["items"] for name in table}
    assert table == want and len(want) >= 7
    quoted = re.search(r"(\d+)\s+recordings -> (\d+) trajectories, ([\d,]+) frames", building)
    assert quoted and [int(x.replace(",", "")) for x in quoted.groups()] == [
        ing["recordings"],
        ing["trajectories"],
        ing["frames"],
    ]
    annotation = (ROOT / "docs" / "annotation.md").read_text()
    m = re.search(r"(\d+) processed trajectories, (\d+) frames", annotation)
    assert m and (int(m[1]), int(m[2])) == (ing["trajectories"], ing["frames"])
    m = re.search(r"(\d+) sub-scenes from (\d+) processed trajectories", annotation)
    assert m and (int(m[1]), int(m[2])) == (seg["items"], ing["trajectories"])


def _run_example(ex: Example, root: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    argv = ex.argv
    if ex.tool == "make":
        import subprocess

        proc = subprocess.run(["make", "-n", *argv], cwd=root, capture_output=True, text=True)
        return proc.returncode, proc.stderr
    old = Path.cwd()
    saved = {k: os.environ.get(k) for k in ex.env}
    os.chdir(root / ex.cd if ex.cd else root)
    os.environ.update(ex.env)
    try:
        with pytest.raises(SystemExit) as exc:
            main(argv)
    finally:
        os.chdir(old)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    cap = capsys.readouterr()
    return int(exc.value.code or 0), cap.err[-2000:]


@pytest.mark.slow
@pytest.mark.parametrize("doc", [str(d.relative_to(ROOT)) for d in DOCS])
def test_every_example_of_the_doc_runs(doc: str, sandbox: Path, capsys: pytest.CaptureFixture[str]) -> None:
    failures = []
    for ex in (e for e in EXAMPLES if e.doc == doc):
        where = f"{ex.doc}:{ex.line}: {ex.tool} {ex.text}"
        try:
            if ex.tool == "lcvn-bench":
                check_options(ex)
            why = _why_not_run(ex)
            if why is not None:
                RESULTS["checked"].append(f"{where}  [needs {why}]")
                continue
            if ex.tool == "lcvn-bench" and ex.argv[0] == "push":
                ex.argv = [*ex.argv, "--dry-run"]  # the Hub's offline stand-in
                RESULTS["stand-in"].append(where)
            if ex.tool == "make":
                RESULTS["stand-in"].append(where)  # `make -n`: the target exists and expands
            t0 = time.perf_counter()
            code, err = _run_example(ex, sandbox, capsys)
            where += f"  ({time.perf_counter() - t0:.1f} s)"
            want = _expected_exit(("make " if ex.tool == "make" else "") + " ".join(ex.argv))
            if code != want:
                failures.append(f"{where}\n    exit {code}, documented {want}: {err.strip()[-600:]}")
            RESULTS["executed"].append(where)
        except AssertionError as exc:
            failures.append(f"{where}\n    {exc}")
    assert failures == [], "\n".join(failures)


@pytest.mark.slow
def test_the_examples_were_counted(capsys: pytest.CaptureFixture[str]) -> None:
    """Runs last: every example was either executed or checked, and most are executed."""
    n = len(EXAMPLES)
    done = len(RESULTS["executed"]) + len(RESULTS["checked"])
    if done < n:
        pytest.skip("run with the per-doc tests (this one reports their counts)")
    with capsys.disabled():
        print(
            f"\ndocs examples: {n} found, {len(RESULTS['executed'])} executed "
            f"({len(RESULTS['stand-in'])} with an offline stand-in), {len(RESULTS['checked'])} "
            "checked against the option tables:"
        )
        for line in RESULTS["executed"]:
            print("  executed:", line)
        for line in RESULTS["checked"]:
            print("  checked:", line)
    assert n >= 50 and len(RESULTS["executed"]) > len(RESULTS["checked"])


# --------------------------------------------------------------------------------------------------
# Exit codes said in prose come from the one table


STATED_EXIT = re.compile(r"\bexit(?:s| code| status)? (\d+)\b", re.I)


def _prose() -> list[tuple[str, str]]:
    out = [(str(d.relative_to(ROOT)), d.read_text(encoding="utf-8")) for d in DOCS]
    out += [(f"lcvn-bench {p} --help", cmd.help or "") for p, cmd in COMMANDS.items()]
    return out


def test_every_exit_code_in_docs_and_help_is_in_the_table() -> None:
    wrong = []
    for where, text in _prose():
        for m in STATED_EXIT.finditer(text):
            code = int(m.group(1))
            around = text[max(0, m.start() - 200) : m.end() + 80]
            if code not in EXIT_CODES:
                wrong.append(f"{where}: exit {code} is not in the table")
            elif code == 1 and not re.search(r"bug|internal|leaderboard check|stale", around):
                # 1 is a bug (a traceback); a command that partly fails exits 4
                wrong.append(f"{where}: '...{around[-120:].strip()}' says exit 1 for a non-bug")
    assert wrong == []


def test_every_command_help_states_only_its_own_exit_codes() -> None:
    wrong = []
    for path, cmd in COMMANDS.items():
        allowed = set(COMMAND_EXITS.get(path, (0, 1, 2, 3, 130)))
        for m in STATED_EXIT.finditer(cmd.help or ""):
            if int(m.group(1)) not in allowed:
                wrong.append(f"{path}: help says exit {m.group(1)}, the command exits {sorted(allowed)}")
    assert wrong == []
