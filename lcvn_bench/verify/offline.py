"""The offline route, for a team whose Label Studio runs elsewhere.

``export_tasks`` writes what ``push`` would send: ``tasks.json`` (Label Studio import format, each task
with its inline prediction), the frame files under ``files/`` (copy them into the server's local-files
document root, or host them anywhere and pass ``url_base``), and the labelling config.
``import_reviews`` reads the project's JSON export (Export -> JSON in the UI) and merges it exactly
like ``pull``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from lcvn_bench.errors import UsageError
from lcvn_bench.tables import atomic_write_bytes, read_table
from lcvn_bench.verify.config import DEFAULT_PROJECT_TITLE, TaskBuildConfig, label_config_path
from lcvn_bench.verify.merge import BadTask
from lcvn_bench.verify.report import PullReport, merge_and_write, reviews_from_tasks
from lcvn_bench.verify.tasks import LOCAL_FILES_URL, build_tasks, write_frames


@dataclass
class ExportReport:
    out_dir: str
    tasks_file: str
    tasks: int
    frames_written: int
    not_needed: int
    skipped: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def export_tasks(
    instructions_path: Path,
    segments_path: Path,
    store_dir: Path,
    out_dir: Path,
    *,
    project_title: str = DEFAULT_PROJECT_TITLE,
    url_base: str = LOCAL_FILES_URL,
    build: TaskBuildConfig = TaskBuildConfig(),
) -> ExportReport:
    """Write ``out_dir/tasks.json``, ``out_dir/files/<subdir>/<project>/<segment>/*.jpg`` and
    ``out_dir/review_v1.xml``. Frame URLs are ``url_base`` + the path under ``files/``: with the default
    ``/data/local-files/?d=``, copy ``files/`` into the server's document root and add a local-files
    storage for ``<root>/<subdir>/<project>``."""
    built = build_tasks(
        read_table(instructions_path, "instructions"),
        read_table(segments_path, "segments"),
        store_dir,
        project_title=project_title,
        config=build,
        url_base=url_base,
    )
    out_dir = Path(out_dir)
    written = write_frames(out_dir / "files", built.tasks)
    tasks_file = out_dir / "tasks.json"
    payload = json.dumps([t.as_import() for t in built.tasks], indent=1, ensure_ascii=False)
    atomic_write_bytes(tasks_file, payload.encode("utf-8"))
    config = label_config_path()
    atomic_write_bytes(out_dir / config.name, config.read_bytes())
    return ExportReport(
        str(out_dir), str(tasks_file), len(built.tasks), written, built.not_needed, list(built.skipped)
    )


def load_export(export_file: Path) -> list[Any]:
    """The task list of a Label Studio JSON export, with a one-line error for anything else."""
    export_file = Path(export_file)
    if not export_file.is_file():
        raise UsageError(f"{export_file}: no such file", hint="export the project from Label Studio as JSON")
    try:
        tasks = json.loads(export_file.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        where = f" at line {exc.lineno}" if isinstance(exc, json.JSONDecodeError) else ""
        raise UsageError(
            f"{export_file}: not a JSON file{where}",
            hint="export the project from Label Studio with Export -> JSON",
        ) from None
    if isinstance(tasks, dict) and "data" in tasks:
        tasks = [tasks]
    if not isinstance(tasks, list):
        raise UsageError(
            f"{export_file}: expected a JSON list of tasks, got a {type(tasks).__name__}",
            hint="export the project from Label Studio with Export -> JSON (not JSON_MIN, CSV or COCO)",
        )
    return tasks


def import_reviews(export_file: Path, instructions_path: Path, out_path: Path) -> PullReport:
    """Merge the reviews of a Label Studio JSON export into the INSTRUCTIONS table, like ``pull``."""
    tasks = load_export(export_file)
    try:
        reviews, skipped = reviews_from_tasks(tasks, strict=True)
    except BadTask as exc:
        raise UsageError(f"{export_file}: {exc}", hint=exc.fix) from None
    report = PullReport(
        source=str(export_file), out_path=str(out_path), tasks_fetched=len(tasks), skipped_tasks=skipped
    )
    return merge_and_write(
        instructions_path, reviews, out_path, report, config={"export_file": str(export_file)}
    )
