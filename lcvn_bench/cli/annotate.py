"""CLI: segment, landmarks, annotate (the coarse annotation stage)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from lcvn_bench.cli.common import (
    WORKDIR_HELP,
    detail,
    from_workdir,
    partial_exit,
    path_argument,
    path_option,
    say,
    store_and_layout,
)

TARGET_HELP = f"A trajectory store (01_trajectories/ or one .parquet file), or {WORKDIR_HELP}."
WORKERS_HELP = "Parallel workers (openai: concurrent requests)."
STYLE_HELP = "Instruction style: concise, intricate, landmark, or all (comma-separated list allowed)."


def _styles(value: str) -> tuple[str, ...]:
    from lcvn_bench.errors import UsageError
    from lcvn_bench.records import STYLES

    parts = [p.strip() for p in value.split(",") if p.strip()]
    if parts == ["all"]:
        return STYLES
    bad = [p for p in parts if p not in STYLES]
    if bad or not parts:
        raise UsageError(
            f"--style {value!r}: unknown style {', '.join(bad) or '(none)'}",
            hint="use concise, intricate, landmark or all",
        )
    return tuple(parts)


def _backend_options(
    backend: str,
    model: str | None,
    base_url: str | None,
    device: str,
    dtype: str,
    frames_as: str,
    workers: int,
) -> dict[str, Any]:
    if backend == "qwen":
        opts: dict[str, Any] = {"device": device, "dtype": dtype, "frames_as": frames_as}
        if model:
            opts["model"] = model
        return opts
    if backend == "openai":
        opts = {"concurrency": workers}
        if model:
            opts["model"] = model
        if base_url:
            opts["base_url"] = base_url
        return opts
    return {}


def _executor(backend: str, workers: int, executor: str) -> Any:
    from lcvn_bench.executor import ExecutorConfig

    # The openai backend spends --workers on concurrent HTTP requests inside one process.
    return ExecutorConfig(kind=executor, workers=1 if backend == "openai" else workers)


def _check_backend(backend: str, allowed: tuple[str, ...]) -> None:
    from lcvn_bench.annotate.backends.base import backend_names
    from lcvn_bench.errors import UsageError

    names = [*allowed, *(n for n in backend_names() if n not in allowed and n not in ("template",))]
    if backend not in names:
        raise UsageError(
            f"--backend {backend!r} is not available here", hint=f"use one of {', '.join(names)}"
        )


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("segment")
    def segment_cmd(
        target: Path | None = path_argument("path", None, metavar="STORE|WORKDIR", help=TARGET_HELP),
        out: Path | None = path_option(
            "out-file",
            None,
            "--out",
            "-o",
            help="Segments table to write (.parquet; default: WORKDIR/02_segments/segments.parquet).",
        ),
        backend: str = typer.Option("heuristic", "--backend", help="heuristic (offline), qwen or openai."),
        model: str | None = typer.Option(
            None, "--model", help="VLM: hub id or local path (qwen), served name (openai)."
        ),
        base_url: str | None = typer.Option(
            None, "--base-url", help="openai: server URL, e.g. http://host:8000/v1."
        ),
        min_len: int = typer.Option(8, "--min-len", help="Minimum frames per sub-scene."),
        max_len: int = typer.Option(
            64, "--max-len", help="Maximum frames per sub-scene (64 = 16 s at 4 Hz)."
        ),
        workers: int = typer.Option(1, "--workers", "-j", help=WORKERS_HELP),
        executor: str = typer.Option("process", "--executor", help="process or ray."),
        device: str = typer.Option("auto", "--device", help="qwen: auto, cpu, cuda, cuda:1 ..."),
        dtype: str = typer.Option("auto", "--dtype", help="qwen: auto, bfloat16, float16, float32."),
    ) -> int:
        """Cut each trajectory into sub-scenes (each becomes one benchmark trajectory).

        Example: lcvn-bench segment work/demo
        Example: lcvn-bench segment work/01_trajectories --out work/02_segments/segments.parquet -j 4
        """
        from lcvn_bench.annotate.segment import SegmentConfig, segment_store

        store, wd = store_and_layout(target)
        out = from_workdir(out, wd, "segments", "--out", "out-file")
        detail(f"store {store} -> {out}")
        _check_backend(backend, ("heuristic", "qwen", "openai"))
        opts = _backend_options(backend, model, base_url, device, dtype, "images", workers)
        rep = segment_store(
            store,
            out,
            config=SegmentConfig(min_len=min_len, max_len=max_len),
            backend=backend,
            backend_options=opts,
            executor=_executor(backend, workers, executor),
        )
        say(
            f"{rep.segments} segments from {rep.trajectories} trajectories "
            f"({rep.segments_per_trajectory} per kept trajectory, {rep.min_len}-{rep.max_len} frames, "
            f"mean {rep.mean_len}) -> {out}"
        )
        for line in rep.skipped:
            typer.echo(f"  skipped {line}", err=True)
        for line in rep.vlm_failed:
            typer.echo(f"  VLM output invalid, heuristic used: {line}", err=True)
        return 0

    @app.command("landmarks")
    def landmarks_cmd(
        target: Path | None = path_argument("path", None, metavar="STORE|WORKDIR", help=TARGET_HELP),
        out: Path | None = path_option(
            "out-file",
            None,
            "--out",
            "-o",
            help="Landmarks table to write (.parquet; default: WORKDIR/03_drafts/landmarks.parquet).",
        ),
        method: str = typer.Option("color", "--method", help="color (palette colour masks), qwen or openai."),
        palette: Path | None = path_option(
            "file", None, "--palette", help='JSON {"name": [r, g, b]}; default: demo world.'
        ),
        model: str | None = typer.Option(
            None, "--model", help="VLM: hub id or local path (qwen), served name (openai)."
        ),
        base_url: str | None = typer.Option(None, "--base-url", help="openai: server URL."),
        workers: int = typer.Option(1, "--workers", "-j", help=WORKERS_HELP),
        executor: str = typer.Option("process", "--executor", help="process or ray."),
        device: str = typer.Option("auto", "--device", help="qwen: device."),
        dtype: str = typer.Option("auto", "--dtype", help="qwen: dtype."),
    ) -> int:
        """Find landmarks in every frame (colour masks for a known palette, or a VLM).

        Example: lcvn-bench landmarks work/demo
        Example: lcvn-bench landmarks work/01_trajectories --out work/03_drafts/landmarks.parquet
        """
        from lcvn_bench.annotate.landmarks import LandmarkConfig, landmarks_store, load_palette

        store, wd = store_and_layout(target)
        out = from_workdir(out, wd, "landmarks", "--out", "out-file")
        detail(f"store {store} -> {out}")
        pal = load_palette(palette) if palette is not None else None
        _check_backend(method, ("color", "qwen", "openai"))
        opts = _backend_options(method, model, base_url, device, dtype, "images", workers)
        rep = landmarks_store(
            store,
            out,
            config=LandmarkConfig(method=method),
            palette=pal,
            backend_options=opts,
            executor=_executor(method, workers, executor),
        )
        say(
            f"{rep.rows} landmark detections in {rep.frames} frames of {rep.trajectories} trajectories"
            f" -> {out}"
        )
        for line in rep.failed:
            typer.echo(f"  failed {line}", err=True)
        return partial_exit(len(rep.failed))

    @app.command("annotate")
    def annotate_cmd(
        target: Path | None = path_argument("path", None, metavar="STORE|WORKDIR", help=TARGET_HELP),
        segments: Path | None = path_option(
            "file",
            None,
            "--segments",
            help="Segments table from `lcvn-bench segment` (default: WORKDIR/02_segments/segments.parquet).",
        ),
        out: Path | None = path_option(
            "out-file",
            None,
            "--out",
            "-o",
            help="Instructions table to write or update (default: WORKDIR/03_drafts/instructions.parquet).",
        ),
        style: str = typer.Option("all", "--style", help=STYLE_HELP),
        backend: str = typer.Option(
            "template", "--backend", help="template (offline), qwen (local) or openai (server)."
        ),
        model: str | None = typer.Option(
            None,
            "--model",
            help="qwen: hub id or local path (default "
            "Qwen/Qwen2.5-VL-7B-Instruct); openai: the served model name.",
        ),
        base_url: str | None = typer.Option(
            None,
            "--base-url",
            help="openai: server URL (or LCVN_BENCH_OPENAI_BASE_URL); the key comes from OPENAI_API_KEY.",
        ),
        landmarks: Path | None = path_option(
            "file",
            None,
            "--landmarks",
            help="Landmarks table from `lcvn-bench landmarks` (default: WORKDIR/03_drafts/landmarks.parquet;"
            " needed by the landmark style).",
        ),
        workers: int = typer.Option(1, "--workers", "-j", help=WORKERS_HELP),
        batch_size: int = typer.Option(
            8, "--batch-size", help="Segments per backend call (qwen: per generate)."
        ),
        executor: str = typer.Option("process", "--executor", help="process or ray."),
        frames_as: str = typer.Option("video", "--frames-as", help="VLM input: video or images."),
        device: str = typer.Option("auto", "--device", help="qwen: auto, cpu, cuda, cuda:1 ..."),
        dtype: str = typer.Option("auto", "--dtype", help="qwen: auto, bfloat16, float16, float32."),
        force: bool = typer.Option(
            False,
            "--force",
            help="Re-draft the styles asked for even where inputs, prompt and model are unchanged "
            "(human-verified rows are still kept).",
        ),
    ) -> int:
        """Draft instructions in the three styles for every segment, with automatic QA flags.

        Re-running is resumable: rows whose inputs, prompt and model are unchanged are kept, and
        human-verified rows (accepted / edited) are never overwritten. In a build work directory
        the inputs and the output default to its numbered layout. The landmark style needs the
        landmarks table (`lcvn-bench landmarks` makes it); without one the command refuses.

        Examples:
          lcvn-bench annotate work/demo --style landmark --force

          lcvn-bench annotate work/01_trajectories --segments seg.parquet --landmarks lm.parquet \\
            --out ins.parquet --style landmark --backend openai --base-url http://gpu-host:8000/v1 -j 8
        """
        from lcvn_bench.annotate.drafting import annotate_segments
        from lcvn_bench.errors import UsageError

        styles = _styles(style)
        store, wd = store_and_layout(target)
        named = target or Path(".")
        segments = from_workdir(segments, wd, "segments", "--segments", "file", f"lcvn-bench segment {named}")
        out = from_workdir(out, wd, "drafts", "--out", "out-file")
        if landmarks is None and wd is not None and wd.landmarks.is_file():
            landmarks = wd.landmarks
        if "landmark" in styles and landmarks is None:
            if wd is not None:
                why, fix = f"{wd.landmarks} does not exist", f"run `lcvn-bench landmarks {named}` first"
            else:
                why = "no --landmarks table was given"
                fix = f"run `lcvn-bench landmarks {named} --out LM.parquet`, then pass --landmarks LM.parquet"
            raise UsageError(f"--style landmark needs the landmarks table: {why}", hint=fix)
        detail(f"store {store}, segments {segments}, landmarks {landmarks} -> {out}")
        _check_backend(backend, ("template", "qwen", "openai"))
        opts = _backend_options(backend, model, base_url, device, dtype, frames_as, workers)
        rep = annotate_segments(
            store,
            segments,
            out,
            styles=styles,
            backend=backend,
            backend_options=opts,
            landmarks_path=landmarks,
            executor=_executor(backend, workers, executor),
            batch_size=batch_size,
            force=force,
        )
        flags = ", ".join(f"{k}={v}" for k, v in rep.flag_counts.items()) or "none"
        say(
            f"{rep.drafted} drafts ({rep.backend} {rep.model_id}, {rep.items_per_s} items/s), "
            f"{rep.kept_unchanged} unchanged, {rep.kept_verified} verified kept, {len(rep.failed)} failed; "
            f"QA flags ({', '.join(styles)}): {flags} -> {out}"
        )
        for line in rep.failed[:20]:
            typer.echo(f"  failed {line}", err=True)
        if rep.missing_trajectories:
            typer.echo(
                f"  {len(rep.missing_trajectories)} segment trajectories not in the store, e.g. "
                f"{rep.missing_trajectories[0]}",
                err=True,
            )
        return partial_exit(len(rep.failed))
