"""VLM paths of segmentation and landmark extraction: build the requests, run them through a
backend, turn answers into table rows. An invalid answer (after the JSON retries) never drops a
trajectory: segmentation falls back to the heuristic and says so, landmarks record the failure."""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from lcvn_bench.annotate import prompts
from lcvn_bench.annotate.backends.base import BackendRequest
from lcvn_bench.annotate.metadata import compute_metadata, render_metadata
from lcvn_bench.annotate.runner import backend_identity, run_batches
from lcvn_bench.executor import ExecutorConfig
from lcvn_bench.progress import track
from lcvn_bench.records import Trajectory
from lcvn_bench.tables import read_table, table_files, table_to_trajectories

if TYPE_CHECKING:
    from lcvn_bench.annotate.landmarks import LandmarkConfig, LandmarkReport
    from lcvn_bench.annotate.segment import SegmentConfig, SegmentReport


def _chunks(items: list[Any], size: int) -> list[list[Any]]:
    return [items[i : i + size] for i in range(0, len(items), max(1, size))]


def _rate(traj: Trajectory) -> float:
    return compute_metadata(traj.xy_m[:2], traj.yaw_rad[:2], step_scale_m=1.0, t_ns=traj.t_ns).rate_hz


def vlm_segments(
    files: list[str],
    config: SegmentConfig,
    backend: str,
    options: dict[str, Any],
    executor: ExecutorConfig,
    report: SegmentReport,
) -> list[dict[str, Any]]:
    from lcvn_bench.annotate.segment import place_cuts, segment_trajectory, segments_for, vlm_scores

    name, model_id = backend_identity(backend, options)
    report.model_id = model_id
    phash = prompts.task_prompt_hash(prompts.SEGMENT_PROMPT)
    schema = prompts.schema("segment")
    trajs: list[Trajectory] = []
    for f in files:
        trajs += table_to_trajectories(read_table(f, "trajectories"))
    requests = []
    metas = {}
    for t in trajs:
        meta = compute_metadata(
            t.xy_m, t.yaw_rad, step_scale_m=t.step_scale_m, t_ns=t.t_ns, config=config.metadata
        )
        metas[t.traj_id] = meta
        idx = prompts.sample_indices(0, len(t), config.max_vlm_frames)
        text = prompts.render_task_prompt(
            prompts.SEGMENT_PROMPT,
            frame_indices=", ".join(map(str, idx)),
            n_frames=len(t),
            metadata=render_metadata(meta),
            min_len=config.min_len,
            max_len=config.max_len,
        )
        requests.append(
            BackendRequest(
                item_id=t.traj_id,
                task="segment",
                prompt=text,
                schema=schema,
                frames_jpeg=tuple(t.frames_jpeg[i] for i in idx),
                frame_indices=tuple(idx),
                rate_hz=meta.rate_hz,
            )
        )
    results = []
    batches = _chunks(requests, config.batch_size)
    for batch in track(
        run_batches(backend, options, batches, json_retries=config.json_retries, executor=executor),
        total=len(batches),
        label="segment",
    ):
        results += batch
    rows: list[dict[str, Any]] = []
    for t, res in zip(trajs, results, strict=True):
        report.trajectories += 1
        if len(t) < config.min_abs_len:
            report.skipped.append(
                f"{t.traj_id}: {len(t)} frames, fewer than min_abs_len={config.min_abs_len}"
            )
            continue
        if res.parsed is None:
            report.vlm_failed.append(f"{t.traj_id}: {res.error}")
            segs, _ = segment_trajectory(t, config)
            for s in segs:
                s["reason"] = f"heuristic fallback ({name} output invalid); {s['reason']}"
            rows += segs
            continue
        score, why = vlm_scores(metas[t.traj_id], res.parsed["boundaries"], config)
        rows += segments_for(t, place_cuts(score, config), why, "vlm", model_id, phash)
    return rows


def vlm_landmarks(
    store_dir: Any,
    config: LandmarkConfig,
    options: dict[str, Any],
    executor: ExecutorConfig,
    report: LandmarkReport,
) -> Iterator[tuple[str, int, str, str, str]]:
    """(traj_id, frame, name, model_id, prompt_hash) for every landmark a VLM names."""
    _name, model_id = backend_identity(config.method, options)
    phash = prompts.task_prompt_hash(prompts.LANDMARKS_PROMPT)
    schema = prompts.schema("landmarks")
    requests = []
    for f in table_files(store_dir):
        for t in table_to_trajectories(read_table(f, "trajectories")):
            report.trajectories += 1
            report.frames += len(t)
            idx = list(range(0, len(t), max(1, config.frame_stride)))
            for chunk in _chunks(idx, config.max_frames_per_request):
                text = prompts.render_task_prompt(
                    prompts.LANDMARKS_PROMPT, frame_indices=", ".join(map(str, chunk))
                )
                requests.append(
                    BackendRequest(
                        item_id=f"{t.traj_id}@{chunk[0]}",
                        task="landmarks",
                        prompt=text,
                        schema=schema,
                        frames_jpeg=tuple(t.frames_jpeg[i] for i in chunk),
                        frame_indices=tuple(chunk),
                        context={"traj_id": t.traj_id},
                        rate_hz=_rate(t) / max(1, config.frame_stride),
                    )
                )
    batches = _chunks(requests, config.batch_size)
    done = run_batches(config.method, options, batches, json_retries=config.json_retries, executor=executor)
    for batch, results in track(zip(batches, done, strict=True), total=len(batches), label="landmarks"):
        for req, res in zip(batch, results, strict=True):
            traj_id = req.context["traj_id"]
            if res.parsed is None:
                report.failed.append(f"{req.item_id}: {res.error}")
                continue
            shown = set(req.frame_indices)
            for entry in res.parsed["frames"]:
                if entry["frame"] not in shown:
                    continue  # a frame the model was not shown: ignore rather than invent
                for lm in dict.fromkeys(n.strip().lower() for n in entry["landmarks"] if n.strip()):
                    yield traj_id, int(entry["frame"]), lm, model_id, phash
