"""The server round trip through label-studio-sdk 2.x: push review tasks, pull the reviews.

Only the calls that were checked against a real Label Studio 1.23 server are used: projects.list /
create / update, import_storage.local.list / create, projects.import_tasks (tasks with their inline
prediction), tasks.list(fields="all"), tasks.update, predictions.create / delete, users.get. Every
error leaves here as an ``EnvironmentProblem`` whose message never holds the token.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from functools import partial
from pathlib import Path
from typing import Any, TypeVar

from lcvn_bench.errors import EnvironmentProblem, UsageError
from lcvn_bench.optional import require
from lcvn_bench.redact import redact
from lcvn_bench.tables import read_table
from lcvn_bench.verify.config import LabelStudioConfig, TaskBuildConfig, label_config_xml, slug
from lcvn_bench.verify.report import PullReport, PushReport, merge_and_write, reviews_from_tasks
from lcvn_bench.verify.tasks import ReviewTask, build_tasks, write_frames

T = TypeVar("T")
IMPORT_BATCH = 200  # tasks per import request (frames are URLs, so a batch stays small)
# task fields the data manager's task list would show as raw text: the metadata panel's HTML (it is
# rendered in the labelling view) and the keys lcvn-bench matches tasks by
HIDDEN_COLUMNS = ("tasks:data.meta_html", "tasks:data.lcvn", "tasks:data.lcvn_key")


class Server:
    """A connected SDK client plus the error handling every call needs."""

    def __init__(self, config: LabelStudioConfig) -> None:
        require("label_studio_sdk", extra="annotate", purpose="the Label Studio review round trip")
        from label_studio_sdk import LabelStudio

        self.config = config
        self._users: dict[int, str] = {}
        self.client = self.call(
            "connect",
            lambda: LabelStudio(base_url=config.url, api_key=config.token, timeout=config.timeout_s),
        )

    def call(self, what: str, fn: Callable[[], T]) -> T:
        import httpx
        from label_studio_sdk.core.api_error import ApiError

        try:
            return fn()
        except ApiError as exc:
            detail = exc.body.get("detail") if isinstance(exc.body, dict) else None
            body = redact(str(detail or exc.body), self.config.token)[:300]
            hint = None
            if exc.status_code in (401, 403):
                hint = (
                    "check LCVN_BENCH_LS_TOKEN; a legacy token needs "
                    "LABEL_STUDIO_ENABLE_LEGACY_API_TOKEN=true at the server's first start, "
                    "a personal access token must not be expired"
                )
            raise EnvironmentProblem(
                f"Label Studio at {self.config.url}: {what} failed with HTTP {exc.status_code}: {body}",
                hint=hint,
            ) from None
        except httpx.HTTPError as exc:
            msg = redact(f"{type(exc).__name__}: {exc}", self.config.token)
            raise EnvironmentProblem(
                f"cannot reach Label Studio at {self.config.url} ({what}): {msg}",
                hint="is the server running? (scripts/labelstudio-server.sh status)",
            ) from None

    # -- projects and storage ---------------------------------------------------------------------
    def find_project(self, title: str) -> Any | None:
        found: list[Any] = self.call("list projects", lambda: list(self.client.projects.list(title=title)))
        exact = [p for p in found if p.title == title]
        return min(exact, key=lambda p: p.id) if exact else None

    def ensure_project(self, title: str, label_config: str) -> tuple[int, bool]:
        project = self.find_project(title)
        if project is None:
            created: Any = self.call(
                "create project",
                lambda: self.client.projects.create(
                    title=title,
                    label_config=label_config,
                    description="lcvn-bench: verify the machine-drafted instructions of each sub-scene",
                    show_skip_button=True,
                ),
            )
            return int(created.id), True
        pid = int(project.id)
        full: Any = self.call("get project", lambda: self.client.projects.get(id=pid))
        if (full.label_config or "").strip() != label_config.strip():
            self.call(
                "update labelling config",
                lambda: self.client.projects.update(id=pid, label_config=label_config),
            )
        return pid, False

    def ensure_review_view(self, project_id: int) -> None:
        """Hide the task fields that are not for reading in the data manager's task list (the
        metadata panel's HTML, shown rendered in the labelling view; the keys lcvn-bench matches on):
        every view of the project gets them hidden, and a project without views gets one."""
        views: list[Any] = self.call("list views", lambda: list(self.client.views.list(project=project_id)))
        for view in views or [None]:
            data = dict(getattr(view, "data", None) or {})
            hidden = dict(data.get("hiddenColumns") or {})
            tabs = ("explore", "labeling")
            if view is not None and all(set(HIDDEN_COLUMNS) <= set(hidden.get(t) or []) for t in tabs):
                continue
            for tab in tabs:
                hidden[tab] = sorted(set(hidden.get(tab) or []) | set(HIDDEN_COLUMNS))
            data["hiddenColumns"] = hidden
            if view is None:
                self.call("create view", partial(self.client.views.create, project=project_id, data=data))
            else:
                update = partial(self.client.views.update, id=str(view.id), project=project_id, data=data)
                self.call("update view", update)

    def ensure_local_storage(self, project_id: int, path: Path) -> int:
        """A local-files import storage for ``path`` (never synced: it only authorises serving the
        frame files; the tasks come from import)."""
        storages = self.call(
            "list storages", lambda: list(self.client.import_storage.local.list(project=project_id))
        )
        for st in storages:
            if st.path and Path(st.path) == path:
                return int(st.id)
        st = self.call(
            "create local-files storage",
            lambda: self.client.import_storage.local.create(
                project=project_id, path=str(path), use_blob_urls=True, title="lcvn-bench frames"
            ),
        )
        return int(st.id)

    def check_serving(self, url_path: str) -> None:
        """GET one frame through the server, so a wrong document root fails here and not in the UI."""
        import httpx

        wrapper = self.client._client_wrapper  # the SDK's own auth headers (token refresh included)
        try:
            r = httpx.get(
                self.config.url + url_path, headers=wrapper.get_headers(), timeout=self.config.timeout_s
            )
        except httpx.HTTPError as exc:
            raise EnvironmentProblem(
                redact(f"cannot fetch a frame from {self.config.url}: {exc}", self.config.token)
            ) from None
        if r.status_code != 200:
            raise EnvironmentProblem(
                f"Label Studio does not serve the frames (GET {url_path} -> HTTP {r.status_code})",
                hint="start the server with LABEL_STUDIO_LOCAL_FILES_SERVING_ENABLED=true and "
                "LABEL_STUDIO_LOCAL_FILES_DOCUMENT_ROOT set to --frames-root "
                "(scripts/labelstudio-server.sh does), or use 'verify export' for a remote server",
            )

    # -- tasks --------------------------------------------------------------------------------------
    def iter_tasks(self, project_id: int) -> Iterator[dict[str, Any]]:
        """Every task with annotations and predictions, page by page (a failure raises mid-way)."""
        pager: Any = self.call(
            "list tasks", lambda: self.client.tasks.list(project=project_id, fields="all", page_size=100)
        )
        it = iter(pager)
        while True:
            item = self.call("list tasks", lambda: next(it, None))
            if item is None:
                return
            yield item.model_dump(mode="json")

    def import_tasks(self, project_id: int, tasks: list[ReviewTask]) -> None:
        for i in range(0, len(tasks), IMPORT_BATCH):
            batch = [t.as_import() for t in tasks[i : i + IMPORT_BATCH]]
            self.call(
                "import tasks",
                partial(self.client.projects.import_tasks, project_id, request=batch, return_task_ids=True),  # type: ignore[arg-type]
            )

    def replace_task(self, task: dict[str, Any], new: ReviewTask) -> None:
        tid = task["id"]
        self.call("update task", lambda: self.client.tasks.update(id=str(tid), data=new.data))
        for pred in task.get("predictions") or []:
            pid = pred["id"] if isinstance(pred, dict) else pred
            self.call("delete prediction", partial(self.client.predictions.delete, id=int(pid)))
        self.call(
            "create prediction",
            lambda: self.client.predictions.create(
                task=int(tid), result=new.prediction["result"], model_version=new.prediction["model_version"]
            ),
        )

    def user_label(self, user_id: int) -> str:
        """A reviewer's e-mail (falls back to ls-user:<id> when the user cannot be read)."""
        if user_id not in self._users:
            try:
                user = self.call("get user", lambda: self.client.users.get(id=user_id))
                self._users[user_id] = user.email or user.username or f"ls-user:{user_id}"
            except EnvironmentProblem:
                self._users[user_id] = f"ls-user:{user_id}"
        return self._users[user_id]


def _key_of(task: dict[str, Any]) -> tuple[str | None, str | None]:
    data = task.get("data") or {}
    lcvn: dict[str, Any] = data["lcvn"] if isinstance(data.get("lcvn"), dict) else {}
    return lcvn.get("segment_id") or data.get("segment_id"), data.get("lcvn_key") or lcvn.get("key")


def _has_reviews(task: dict[str, Any]) -> bool:
    return any(not a.get("was_cancelled") for a in task.get("annotations") or [])


def push_for_review(
    instructions_path: Path,
    segments_path: Path,
    store_dir: Path,
    *,
    config: LabelStudioConfig,
    frames_root: Path,
    build: TaskBuildConfig = TaskBuildConfig(),
) -> PushReport:
    """Create or reuse the review project, write the frames under ``frames_root`` (the server's
    local-files document root) and import one task per segment still to review, idempotently:
    a task whose key is on the server is left alone, an unreviewed task of the same segment with an
    older key gets the new drafts, a reviewed one is kept and a new task is added."""
    frames_root = Path(frames_root).resolve()
    if not frames_root.is_dir():
        raise UsageError(
            f"--frames-root {frames_root} is not a directory",
            hint="pass the server's LABEL_STUDIO_LOCAL_FILES_DOCUMENT_ROOT",
        )
    built = build_tasks(
        read_table(instructions_path, "instructions"),
        read_table(segments_path, "segments"),
        store_dir,
        project_title=config.project_title,
        config=build,
    )
    server = Server(config)
    project_id, created = server.ensure_project(config.project_title, label_config_xml())
    server.ensure_review_view(project_id)
    report = PushReport(
        url=config.url,
        project_id=project_id,
        project_title=config.project_title,
        project_created=created,
        storage_id=None,
        frames_root=str(frames_root),
        tasks_built=len(built.tasks),
        not_needed=built.not_needed,
        skipped=list(built.skipped),
    )
    if not built.tasks:
        return report
    report.frames_written = write_frames(frames_root, built.tasks)
    storage_dir = frames_root / build.frames_subdir / slug(config.project_title)
    report.storage_id = server.ensure_local_storage(project_id, storage_dir)
    server.check_serving(built.tasks[0].data["frames"][0])

    by_segment: dict[str, list[dict[str, Any]]] = {}
    for task in server.iter_tasks(project_id):
        sid, _ = _key_of(task)
        if sid:
            by_segment.setdefault(sid, []).append(task)
    to_import: list[ReviewTask] = []
    for new in built.tasks:
        existing = by_segment.get(new.segment_id, [])
        same = [t for t in existing if _key_of(t)[1] == new.key]
        if same:
            if any(_has_reviews(t) for t in same):
                report.awaiting_pull += 1
            else:
                report.unchanged += 1
            continue
        open_tasks = [t for t in existing if not _has_reviews(t)]
        if open_tasks:
            server.replace_task(open_tasks[0], new)
            report.updated += 1
        else:
            to_import.append(new)
    server.import_tasks(project_id, to_import)
    report.created = len(to_import)
    return report


def fetch_review_tasks(server: Server, project_id: int) -> tuple[list[dict[str, Any]], str | None]:
    """All tasks that could be fetched, and the error that stopped the fetch (None when complete)."""
    tasks: list[dict[str, Any]] = []
    try:
        for task in server.iter_tasks(project_id):
            tasks.append(task)
    except EnvironmentProblem as exc:
        return tasks, str(exc)
    return tasks, None


def pull_reviews(instructions_path: Path, *, config: LabelStudioConfig, out_path: Path) -> PullReport:
    """Fetch every review of the project and merge it into the INSTRUCTIONS table at
    ``instructions_path``, written atomically to ``out_path``. When the server fails midway, what
    was fetched is merged and written, and the report says ``complete=False`` with the error."""
    server = Server(config)
    project = server.find_project(config.project_title)
    if project is None:
        raise UsageError(
            f"no project titled '{config.project_title}' on {config.url}",
            hint="run 'lcvn-bench verify push' first or pass --project",
        )
    tasks, error = fetch_review_tasks(server, int(project.id))
    report = PullReport(
        source=config.url,
        out_path=str(out_path),
        tasks_fetched=len(tasks),
        complete=error is None,
        error=error,
    )
    user_ids = {a.get("completed_by") for t in tasks for a in t.get("annotations") or []}
    users = {uid: server.user_label(uid) for uid in user_ids if isinstance(uid, int)}
    reviews, report.skipped_tasks = reviews_from_tasks(tasks, users, strict=False)
    merge_and_write(instructions_path, reviews, out_path, report, config=config.public())
    return report
