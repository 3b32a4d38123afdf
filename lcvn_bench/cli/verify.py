"""CLI: verify — human review of the instruction drafts in Label Studio (push, pull, export, import,
stats). Each command calls one function of ``lcvn_bench.verify``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from lcvn_bench.cli.common import WORKDIR_HELP, from_workdir, path_argument, path_option, workdir_of
from lcvn_bench.errors import EXIT_PARTIAL

verify_app = typer.Typer(
    name="verify",
    help=(
        "Human verification of instruction drafts in a Label Studio server.\n\n"
        "Flow: push (tasks + frames to the server) -> reviewers accept / edit / reject each style in the UI "
        "-> pull (merge into the instructions table) -> stats. For a server elsewhere: export -> "
        "(import tasks.json there, review, export JSON) -> import.\n\n"
        "Server and token come from --url/--token or LCVN_BENCH_LS_URL / LCVN_BENCH_LS_TOKEN "
        "(LABEL_STUDIO_URL / LABEL_STUDIO_API_KEY); scripts/labelstudio-server.sh start prints them.\n\n"
        "Example: lcvn-bench verify push work/demo && lcvn-bench verify pull work/demo"
    ),
    no_args_is_help=True,
)

URL_OPT = typer.Option(
    None, "--url", help="Label Studio URL (default: $LCVN_BENCH_LS_URL or $LABEL_STUDIO_URL)."
)
TOKEN_OPT = typer.Option(
    None,
    "--token",
    help="API token, legacy or personal access token (default: $LCVN_BENCH_LS_TOKEN or "
    "$LABEL_STUDIO_API_KEY). Prefer the variable: options show up in the process list.",
    show_default=False,
)
PROJECT_OPT = typer.Option(None, "--project", help="Project title (created on first push, reused by title).")
REPORT_OPT = path_option(
    "out-file", None, "--report", help="Also write the full report as JSON to this file."
)
WORKDIR_ARG = path_argument(
    "dir", None, metavar="WORKDIR", help=f"The inputs' {WORKDIR_HELP}; options override."
)


def _write_report(path: Path | None, report: dict[str, Any]) -> None:
    if path is not None:
        from lcvn_bench.tables import atomic_write_bytes

        atomic_write_bytes(path, (json.dumps(report, indent=2) + "\n").encode())


def _ls_config(url: str | None, token: str | None, project: str | None) -> Any:
    from lcvn_bench.verify.config import LabelStudioConfig

    return LabelStudioConfig.from_env(url=url, token=token, project_title=project)


@verify_app.command("push")
def push(
    workdir: Path | None = WORKDIR_ARG,
    instructions: Path | None = path_option(
        "file",
        None,
        "--instructions",
        help="INSTRUCTIONS table (default: WORKDIR/04_verified/instructions.parquet, else 03_drafts).",
    ),
    segments: Path | None = path_option(
        "file", None, "--segments", help="SEGMENTS table (default: WORKDIR/02_segments/segments.parquet)."
    ),
    store: Path | None = path_option(
        "path", None, "--store", help="Trajectories store (default: WORKDIR/01_trajectories/)."
    ),
    frames_root: Path | None = path_option(
        "out-dir",
        None,
        "--frames-root",
        help="The server's local-files document root; frames are written under it "
        "(default: $LCVN_BENCH_LS_ROOT, then $LABEL_STUDIO_LOCAL_FILES_DOCUMENT_ROOT).",
    ),
    max_frames: int = typer.Option(16, "--max-frames", help="Frames shown per sub-scene (evenly spaced)."),
    url: str | None = URL_OPT,
    token: str | None = TOKEN_OPT,
    project: str | None = PROJECT_OPT,
    report: Path | None = REPORT_OPT,
) -> int:
    """Create/reuse the review project and import one task per sub-scene still to review.

    Re-running adds nothing for unchanged drafts and updates the drafts of tasks nobody reviewed yet.

    Example:
      eval "$(scripts/labelstudio-server.sh start)"
      lcvn-bench verify push work/demo
      lcvn-bench verify push --instructions W/03_drafts/instructions.parquet
        --segments W/02_segments/segments.parquet --store W/01_trajectories
    """
    from lcvn_bench.errors import UsageError
    from lcvn_bench.verify.client import push_for_review
    from lcvn_bench.verify.config import TaskBuildConfig, frames_root_from_env

    wd = None if None not in (instructions, segments, store) and workdir is None else workdir_of(workdir)
    instructions = instructions or _instructions_of(wd)
    segments = from_workdir(segments, wd, "segments", "--segments", "file")
    store = from_workdir(store, wd, "trajectories", "--store", "path")
    root = frames_root_from_env(frames_root)
    if root is None:
        raise UsageError("no frames root", hint="pass --frames-root (the server's local-files document root)")
    rep = push_for_review(
        instructions,
        segments,
        store,
        config=_ls_config(url, token, project),
        frames_root=root,
        build=TaskBuildConfig(max_frames=max_frames),
    )
    _write_report(report, rep.to_dict())
    typer.echo(
        f"project {rep.project_id} '{rep.project_title}' at {rep.url}: {rep.created} created, {rep.updated} "
        f"updated, {rep.unchanged} unchanged, {rep.awaiting_pull} reviewed (pull them), "
        f"{rep.frames_written} frame files written, {rep.not_needed} segments need no review"
    )
    for line in rep.skipped:
        typer.echo(f"skipped {line}", err=True)
    return 0


@verify_app.command("pull")
def pull(
    workdir: Path | None = WORKDIR_ARG,
    instructions: Path | None = path_option(
        "file",
        None,
        "--instructions",
        help="INSTRUCTIONS table the reviews merge into (default: WORKDIR/04_verified, else 03_drafts).",
    ),
    out: Path | None = path_option(
        "out-file",
        None,
        "--out",
        "-o",
        help="Merged table to write (default: WORKDIR/04_verified/instructions.parquet).",
    ),
    url: str | None = URL_OPT,
    token: str | None = TOKEN_OPT,
    project: str | None = PROJECT_OPT,
    report: Path | None = REPORT_OPT,
) -> int:
    """Fetch the reviews of the project and merge them into the instructions table.

    accept -> accepted, edited -> edited (draft kept in draft_text), reject -> rejected (re-drafted
    later); a verified human edit is never overwritten by a later re-draft. If the server fails midway,
    the reviews fetched so far are merged and written, and the command exits 4 (partly done).

    Example:
      lcvn-bench verify pull work/demo
      lcvn-bench verify pull --instructions W/03_drafts/instructions.parquet
        --out W/04_verified/instructions.parquet
    """
    from lcvn_bench.verify.client import pull_reviews

    wd = None if instructions is not None and out is not None and workdir is None else workdir_of(workdir)
    instructions = instructions or _instructions_of(wd)
    out = from_workdir(out, wd, "verified", "--out", "out-file")

    rep = pull_reviews(instructions, config=_ls_config(url, token, project), out_path=out)
    _write_report(report, rep.to_dict())
    _echo_merge(rep)
    if not rep.complete:
        typer.echo(f"lcvn-bench: error: pull incomplete, merged what was fetched: {rep.error}", err=True)
        return EXIT_PARTIAL
    return 0


def _echo_merge(rep: Any) -> None:
    m = rep.merge
    changed = ", ".join(f"{n} {s}" for s, n in sorted(m.get("changed", {}).items())) or "no rows"
    typer.echo(
        f"{rep.tasks_reviewed}/{rep.tasks_fetched} tasks reviewed ({rep.annotations} annotations) from "
        f"{rep.source}: changed {changed}; {m.get('unchanged', 0)} unchanged, {m.get('pending', 0)} pending, "
        f"{m.get('stale', 0)} stale, {m.get('kept_over_redraft', 0)} human texts kept over re-drafts "
        f"-> {rep.out_path}"
    )
    for line in rep.skipped_tasks + m.get("problems", []):
        typer.echo(f"skipped {line}", err=True)


@verify_app.command("export")
def export(
    instructions: Path = path_option("file", ..., "--instructions", help="INSTRUCTIONS table."),
    segments: Path = path_option("file", ..., "--segments", help="SEGMENTS table."),
    store: Path = path_option("path", ..., "--store", help="Trajectories store."),
    out: Path = path_option(
        "out-dir", ..., "--out", "-o", help="Folder for tasks.json, files/ and the labelling config."
    ),
    url_base: str = typer.Option(
        "/data/local-files/?d=", "--url-base", help="Prefix of the frame URLs (path under files/ follows)."
    ),
    project: str | None = PROJECT_OPT,
    max_frames: int = typer.Option(16, "--max-frames", help="Frames shown per sub-scene (evenly spaced)."),
) -> int:
    """Write review tasks as Label Studio JSON (with predictions) plus the frame files.

    For a server elsewhere: copy files/ into its document root, create a project with
    review_v1.xml, add a local-files storage for the copied folder, import tasks.json.

    Example:
      lcvn-bench verify export --instructions W/03_drafts/instructions.parquet
        --segments W/02_segments/segments.parquet --store W/01_trajectories --out review_bundle
    """
    from lcvn_bench.verify.config import DEFAULT_PROJECT_TITLE, TaskBuildConfig
    from lcvn_bench.verify.offline import export_tasks

    rep = export_tasks(
        instructions,
        segments,
        store,
        out,
        project_title=project or DEFAULT_PROJECT_TITLE,
        url_base=url_base,
        build=TaskBuildConfig(max_frames=max_frames),
    )
    typer.echo(f"{rep.tasks} tasks -> {rep.tasks_file}, {rep.frames_written} frame files under {out}/files")
    for line in rep.skipped:
        typer.echo(f"skipped {line}", err=True)
    return 0


@verify_app.command("import")
def import_(
    export_file: Path = path_argument(
        "file", ..., metavar="EXPORT_FILE", help="Label Studio JSON export of the review project."
    ),
    instructions: Path = path_option(
        "file", ..., "--instructions", help="INSTRUCTIONS table the reviews merge into."
    ),
    out: Path = path_option("out-file", ..., "--out", "-o", help="Merged table to write."),
    report: Path | None = REPORT_OPT,
) -> int:
    """Merge a Label Studio JSON export (Export -> JSON) into the instructions table, exactly like pull.

    Example:
      lcvn-bench verify import project-1-at-2026-12-13.json
        --instructions W/03_drafts/instructions.parquet --out W/04_verified/instructions.parquet
    """
    from lcvn_bench.verify.offline import import_reviews

    rep = import_reviews(export_file, instructions, out)
    _write_report(report, rep.to_dict())
    _echo_merge(rep)
    return 0


@verify_app.command("stats")
def stats(
    instructions: Path = path_option(
        "file", ..., "--instructions", help="Merged INSTRUCTIONS table (after pull/import)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the full statistics as JSON."),
) -> int:
    """Review statistics per style (after pull or import).

    Accepted / edited / rejected / pending, edit rate, mean normalised edit distance draft -> final,
    acceptance per QA flag, pairwise agreement where tasks have several annotations.

    Example:
      lcvn-bench verify stats --instructions W/04_verified/instructions.parquet
    """
    from lcvn_bench.verify.stats import review_stats

    st = review_stats(instructions)
    if as_json:
        typer.echo(json.dumps(st, indent=2))
        return 0
    typer.echo(
        f"{'style':10} {'acc':>5} {'edit':>5} {'rej':>5} {'pend':>5} "
        f"{'edit%':>6} {'rej%':>6} {'nED':>6} {'agree':>6}"
    )
    for style, s in st["styles"].items():
        ag = st["agreement"].get(style, {}).get("agreement")
        typer.echo(
            f"{style:10} {s['accepted']:5d} {s['edited']:5d} {s['rejected']:5d} {s['pending']:5d} "
            f"{_pct(s['edit_rate']):>6} {_pct(s['rejection_rate']):>6} "
            f"{_num(s['mean_norm_edit_distance']):>6} "
            f"{_pct(ag):>6}"
        )
    flags = st["overall"]["per_qa_flag"]
    if flags:
        typer.echo("QA flag            reviewed  accepted  rejected  rej%")
        for flag, f in flags.items():
            typer.echo(
                f"{flag:18} {f['reviewed']:8d} {f['accepted']:9d} {f['rejected']:9d} "
                f"{_pct(f['rejection_rate']):>5}"
            )
    return 0


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.0f}%"


def _num(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def _instructions_of(wd: Any) -> Path:
    """The instructions a review reads in a work directory: the verified table once it exists (it
    carries earlier decisions), else the drafts."""
    from lcvn_bench.errors import UsageError

    if wd is None:
        raise UsageError(
            "--instructions is needed: no build work directory was given or found around the current folder",
            hint="pass --instructions FILE, or a work directory such as work/demo",
        )
    for path in (wd.verified, wd.drafts):
        if path.is_file():
            return Path(path)
    raise UsageError(f"{wd.drafts}: no instructions to review", hint=f"run `lcvn-bench annotate {wd.root}`")


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""
    app.add_typer(verify_app, name="verify")
