"""Run a build: every stage in order, skipping those whose stamp is still valid.

A stage re-runs when its config or any output it reads changed (its key), when its outputs were
touched after it finished (their digest), or when ``--from`` names it or an earlier stage. Inside a
stage, writes are atomic (tables, manifests, staged-and-renamed folders; ingest keeps one part file
per recording and skips recordings already done), so a build killed at any point loses at most the
unfinished stage's work and never leaves a half-written output that a later stage could read.
"""

from __future__ import annotations

import fcntl
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from lcvn_bench.builder.stages import STAGES, BuildConfig, Context, check_config, stage_names
from lcvn_bench.builder.workdir import (
    WorkDir,
    digest_outputs,
    kill_hook,
    read_stamp,
    stage_key,
    tree_fingerprint,
    write_json,
)
from lcvn_bench.errors import EXIT_PARTIAL, Interrupted, UsageError

# Stages that keep their finished parts when interrupted (the others redo the stage as a whole).
RESUMES_PARTS = {
    "ingest": "finished recordings are kept",
    "landmarks": "finished trajectories are kept",
    "annotate": "drafts written at each checkpoint are kept",
}


@dataclass
class StageResult:
    name: str
    status: str  # "ran" or "cached"
    seconds: float
    counts: dict[str, Any] = field(default_factory=dict)


@dataclass
class BuildReport:
    workdir: str
    stages: list[StageResult] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def dataset_dir(self) -> str | None:
        done = {s.name for s in self.stages}
        return str(WorkDir(Path(self.workdir)).dataset) if "export" in done else None

    @property
    def failed_recordings(self) -> int:
        return sum(int(s.counts.get("failed") or 0) for s in self.stages if s.name == "ingest")

    @property
    def exit_code(self) -> int:
        """0, or EXIT_PARTIAL when raw recordings failed (the table of docs/cli.md, as ``ingest``)."""
        return EXIT_PARTIAL if self.failed_recordings else 0

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "dataset_dir": self.dataset_dir, "exit_code": self.exit_code}

    def render(self) -> str:
        head = f"{'stage':<10} {'status':<7} {'seconds':>8} {'items':>7}  details"
        lines = [head, "-" * 72]
        for s in self.stages:
            items = s.counts.get("items", "")
            detail = _detail(s)
            lines.append(f"{s.name:<10} {s.status:<7} {s.seconds:>8.2f} {items!s:>7}  {detail}")
        lines.append("-" * 72)
        total = sum(s.seconds for s in self.stages if s.status == "ran")
        lines.append(f"work directory: {self.workdir}   ({total:.1f} s of stage work in this run)")
        if self.dataset_dir:
            w = WorkDir(Path(self.workdir))
            lines.append(f"dataset:        {w.dataset}   (load: datasets.load_dataset('{w.dataset}'))")
            lines.append(f"LCVN folders:   {w.lcvn}")
            lines.append(f"private (test): {w.private}   (ground truth: keep it off the Hub)")
        lines += [f"warning: {m}" for m in self.warnings]
        return "\n".join(lines)


def _detail(s: StageResult) -> str:
    c = s.counts
    if s.name == "ingest":
        return (
            f"{c.get('trajectories')} trajectories, {c.get('frames')} frames, "
            f"{c.get('failed')} failed recordings"
        )
    if s.name in ("split", "export"):
        per = c.get("per_split") or c.get("splits") or {}
        return ", ".join(f"{k} {v}" for k, v in per.items())
    if s.name == "verify":
        return ", ".join(f"{k} {v}" for k, v in (c.get("status") or {}).items())
    if s.name == "push":
        return str(c.get("url", ""))
    return ""


class _Lock:
    """One build per work directory at a time (an advisory lock the OS drops when the process dies)."""

    def __init__(self, root: Path) -> None:
        root.mkdir(parents=True, exist_ok=True)
        self.path = root / ".lock"
        self.fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)

    def __enter__(self) -> _Lock:
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            os.close(self.fd)
            raise UsageError(f"{self.path.parent}: another build is running in this work directory") from exc
        return self

    def __exit__(self, *exc: object) -> None:
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)


@contextmanager
def _ray_connection(config: BuildConfig) -> Iterator[None]:
    """With ``--executor ray``, connect (or start a local instance) once for the whole build, so the
    stages share it instead of each starting and stopping its own."""
    if config.executor != "ray":
        yield
        return
    from lcvn_bench.optional import require

    ray: Any = require("ray", extra="scale", purpose="--executor ray")
    if ray.is_initialized():
        yield
        return
    if config.ray_address:
        ray.init(address=config.ray_address, log_to_driver=False)
    else:
        ray.init(num_cpus=config.workers, include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


def run_build(
    config: BuildConfig, *, on_stage: Callable[[str, int, int, str], None] | None = None
) -> BuildReport:
    """Run (or resume) the build described by ``config``; ``on_stage(name, i, n, status)`` is called
    when a stage starts ("running") or is skipped ("cached"), for the CLI to show progress."""
    check_config(config)
    wd = WorkDir(Path(config.out).resolve())
    names = stage_names(config)
    if config.until:
        names = names[: names.index(config.until) + 1]
    force_from = names.index(config.from_stage) if config.from_stage in names else None
    report = BuildReport(str(wd.root))
    digests: dict[str, str] = {}
    with _Lock(wd.root), _ray_connection(config):
        _sweep_temporaries(wd.root)
        write_json(wd.root / "build_config.json", config.public())
        for i, name in enumerate(names):
            st = STAGES[name]
            inputs = {d: digests[d] for d in st.deps if d in digests}
            if name == "ingest" and not config.demo:
                inputs["raw"] = tree_fingerprint(Path(config.raw or ""))
            key = stage_key(name, st.config(config), inputs)
            stamp = read_stamp(wd.stamp_path(name))
            forced = force_from is not None and i >= force_from
            if (
                not forced
                and stamp is not None
                and stamp.get("key") == key
                and digest_outputs(st.outputs(wd), config.fingerprint) == stamp.get("output_digest")
            ):
                digests[name] = str(stamp["output_digest"])
                if on_stage:
                    on_stage(name, i, len(names), "cached")
                prev = read_stamp(wd.report_path(name)) or {}
                report.stages.append(StageResult(name, "cached", 0.0, prev.get("counts", {})))
                continue
            wd.stamp_path(name).unlink(missing_ok=True)  # from here on the stage counts as not done
            if on_stage:
                on_stage(name, i, len(names), "running")
            t0 = time.perf_counter()
            try:
                counts = st.run(Context(config, wd, inputs))
            except KeyboardInterrupt:
                raise Interrupted(
                    f"interrupted in stage {name} ({i + 1}/{len(names)}); the stages before it are "
                    "finished and kept",
                    hint="re-run the same command to resume"
                    + (f" ({RESUMES_PARTS[name]})" if name in RESUMES_PARTS else ""),
                ) from None
            seconds = round(time.perf_counter() - t0, 3)
            out_digest = digest_outputs(st.outputs(wd), config.fingerprint)
            write_json(
                wd.report_path(name),
                {
                    "stage": name,
                    "seconds": seconds,
                    "counts": counts,
                    "inputs": inputs,
                    "config": st.config(config),
                },
            )
            kill_hook(name, "before-stamp")
            write_json(
                wd.stamp_path(name),
                {
                    "stage": name,
                    "key": key,
                    "output_digest": out_digest,
                    "seconds": seconds,
                    "finished_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                },
            )
            digests[name] = out_digest
            report.stages.append(StageResult(name, "ran", seconds, counts))
    report.warnings += _warnings(report, config)
    write_json(wd.reports / "build.json", report.to_dict())
    return report


def _sweep_temporaries(root: Path) -> None:
    """Remove the temporary files a killed run left (atomic writes use hidden ``.<name>.*.tmp`` files
    next to their target). Safe: this build holds the work directory's lock."""
    for f in root.rglob(".*.tmp"):
        if f.is_file():
            f.unlink(missing_ok=True)


def _warnings(report: BuildReport, config: BuildConfig) -> list[str]:
    out = []
    for s in report.stages:
        if s.name == "ingest" and s.counts.get("failed"):
            out.append(
                f"{s.counts['failed']} raw recording(s) failed to ingest (see 01_trajectories/_report.json)"
            )
        if s.name == "verify" and s.counts.get("note"):
            out.append(str(s.counts["note"]))
        if s.name == "export":
            if s.counts.get("dropped"):
                out.append(
                    f"{s.counts['dropped']} trajectory(ies) left out of the export "
                    "(see 06_dataset/export_report.json)"
                )
            out += [str(n) for n in s.counts.get("notes", []) if "not available" in str(n)]
    return out
