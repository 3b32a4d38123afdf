"""Run a registered predictor over a split and write ``predictions.jsonl`` (format version 1).

The episodes come from the split's ground-truth manifest (given, or built from the dataset with the
scorer's ``manifest_from_dataset``), so the predictions cover exactly the episodes the scorer scores,
in the manifest's order. A split published without answers (the public test split) has no manifest
to build; its episodes are then read from the dataset rows (every row x every style with a
non-empty instruction), which only a predictor that needs neither GT actions nor GT frames can use.

Imagined frames are written as PNGs under ``<out stem>.frames/`` next to the predictions file, one
folder per episode, with paths relative to the predictions file's directory.
"""

from __future__ import annotations

import dataclasses
import io
import os
import re
import shutil
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench import __version__
from lcvn_bench.errors import UsageError
from lcvn_bench.hashing import sha256_bytes
from lcvn_bench.predictors.interface import (
    U8,
    EpisodeInput,
    ImaginationSpec,
    ImaginationTask,
    OneStepQuery,
    Prediction,
    Predictor,
    RolloutQuery,
    resize_256,
)
from lcvn_bench.predictors.registry import create_predictor
from lcvn_bench.predictors.training_set import load_training, split_files
from lcvn_bench.progress import track
from lcvn_bench.records import SPLITS, STYLES

PREDICTIONS_FORMAT = "lcvn-bench/predictions"
PREDICTIONS_VERSION = 1
MAX_ACTIONS = 256
MAX_STEP_M = 10.0


# --------------------------------------------------------------------------------------------------
# Episodes


def _manifest_inputs(manifest: Mapping[str, Any], predictor: Predictor) -> list[EpisodeInput]:
    from lcvn_bench.scoring.manifest import manifest_episodes

    out = []
    for e in manifest_episodes(manifest, with_frames=True):
        out.append(
            EpisodeInput(
                id=e.id,
                trajectory_id=e.trajectory_id,
                source=e.source,
                style=e.style,
                instruction=e.instruction,
                start_frame_jpeg=e.start_frame_jpeg,
                gt_actions=e.actions.copy() if predictor.uses_ground_truth else None,
            )
        )
    return out


def public_inputs(dataset_dir: str | Path, split: str) -> list[EpisodeInput]:
    """Episodes of a split published without answers: every row x style with an instruction, by id."""
    from lcvn_bench.dataset.rows import iter_export_rows

    if not split_files(dataset_dir, split):
        raise UsageError(f"{dataset_dir} has no {split} split (no data/{split}-*.parquet)")
    out = []
    for row in iter_export_rows(dataset_dir, split, columns=["id", "source", "frames", "instructions"]):
        texts = row["instructions"] or {}
        frames = row["frames"] or []
        start = frames[0].get("bytes") if frames else None  # only the start frame is published
        for style in STYLES:
            if texts.get(style):
                out.append(
                    EpisodeInput(
                        id=f"{row['id']}#{style}",
                        trajectory_id=row["id"],
                        source=row["source"],
                        style=style,
                        instruction=texts[style],
                        start_frame_jpeg=start,
                    )
                )
    out.sort(key=lambda e: e.id)
    return out


def _with_start_frames(inputs: list[EpisodeInput], dataset_dir: Path, split: str) -> list[EpisodeInput]:
    """The episodes with their start frames from the dataset rows, read a row group at a time."""
    from lcvn_bench.dataset.rows import iter_export_rows

    wanted = {e.trajectory_id for e in inputs}
    start: dict[str, bytes] = {}
    for row in iter_export_rows(dataset_dir, split, columns=["id", "frames"]):
        if row["id"] in wanted and row["frames"]:
            start[row["id"]] = row["frames"][0]["bytes"]
    return [dataclasses.replace(e, start_frame_jpeg=start.get(e.trajectory_id)) for e in inputs]


class _FrameCache:
    """GT frames of the latest trajectory, resized to 256x256 (a trajectory's episodes are adjacent)."""

    def __init__(self, manifest: Mapping[str, Any]) -> None:
        self.manifest = manifest
        self.tid: str | None = None
        self.frames: list[U8] = []

    def get(self, tid: str) -> list[U8]:
        from lcvn_bench.scoring.manifest import gt_jpeg_frames

        if tid != self.tid:
            self.frames = [resize_256(j) for j in gt_jpeg_frames(self.manifest, tid)]
            self.tid = tid
        return self.frames


def imagination_task(
    frames: list[U8], actions: np.ndarray, spec: ImaginationSpec, protocol: str | None = None
) -> ImaginationTask:
    """The one-step and rollout queries of one episode under ``protocol`` (default: the current
    one); which frames are targets is ``lcvn_bench.scoring.targets``'s single definition."""
    from lcvn_bench.scoring.protocol import DEFAULT_PROTOCOL, load_protocol
    from lcvn_bench.scoring.targets import rules_of

    rules = rules_of(load_protocol(protocol or DEFAULT_PROTOCOL))
    k, n, t_frames = spec.context_frames, spec.rollout_steps, len(frames)
    one_step: tuple[OneStepQuery, ...] = ()
    if spec.one_step:
        one_step = tuple(
            OneStepQuery(t=t, context=np.stack(frames[t - k : t]), action=actions[t - 1].copy())
            for t in rules.one_step_required(k, t_frames)
        )
    rollout = None
    n_ro = rules.rollout_length(k, n, t_frames)
    if n_ro:
        s = rules.start(k)
        rollout = RolloutQuery(
            context=np.stack(frames[s - k : s]), actions=actions[s - 1 : s - 1 + n_ro].copy()
        )
    return ImaginationTask(spec=spec, one_step=one_step, rollout=rollout)


# --------------------------------------------------------------------------------------------------
# Output


_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


def episode_dir_name(episode_id: str) -> str:
    """A file-system-safe, collision-free folder name for an episode's frames."""
    return f"{_SAFE.sub('_', episode_id)[:80]}-{sha256_bytes(episode_id.encode())[:8]}"


def _png(frame: Any) -> bytes:
    from PIL import Image

    arr = np.asarray(frame)
    if arr.shape != (256, 256, 3) or arr.dtype != np.uint8:
        raise ValueError(f"imagined frames must be (256, 256, 3) uint8, got {arr.shape} {arr.dtype}")
    buf = io.BytesIO()
    # Level 1: several times faster than the default on camera images, files ~10% larger.
    Image.fromarray(arr, mode="RGB").save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def _check_actions(eid: str, actions: np.ndarray, name: str) -> None:
    """Fail early, naming the episode, when a predictor returns what the scorer would reject."""
    if len(actions) > MAX_ACTIONS:
        raise ValueError(f"{name}: episode {eid}: {len(actions)} actions (at most {MAX_ACTIONS})")
    if not np.isfinite(actions).all():
        raise ValueError(f"{name}: episode {eid}: non-finite action values")
    if len(actions) and (
        np.abs(actions[:, 2]).max() > np.pi or np.hypot(actions[:, 0], actions[:, 1]).max() > MAX_STEP_M
    ):
        raise ValueError(f"{name}: episode {eid}: |dyaw| > pi or a step longer than {MAX_STEP_M} m")


def episode_record(
    ep: EpisodeInput, pred: Prediction, spec: ImaginationSpec | None, frames_root: Path, base: Path, name: str
) -> dict[str, Any]:
    """The JSON object of one episode; writes its imagined frames under ``frames_root``."""
    _check_actions(ep.id, pred.actions, name)
    rec: dict[str, Any] = {"id": ep.id, "actions": pred.actions.tolist(), "stop": bool(pred.stop)}
    if spec is not None:
        task = ep.imagination
        folder = frames_root / episode_dir_name(ep.id)
        folder.mkdir(parents=True, exist_ok=True)
        encoded: dict[int, tuple[Any, bytes]] = {}  # the same array returned twice is encoded once

        def save(path: Path, frame: Any) -> str:
            key = id(frame)
            if key not in encoded:
                encoded[key] = (frame, _png(frame))  # keep the array alive so its id is not reused
            # Plain writes: the folder is new for this run and the predictions file is written last.
            path.write_bytes(encoded[key][1])
            return path.relative_to(base).as_posix()

        block: dict[str, Any] = {"one_step": None, "rollout": None}
        if spec.one_step:
            want = [q.t for q in task.one_step] if task is not None else []
            got = pred.one_step or {}
            if sorted(got) != want:
                raise ValueError(
                    f"{name}: episode {ep.id}: one-step frames for t={sorted(got)}, expected {want}"
                )
            entries = []
            for t in want:
                entries.append({"t": t, "frame": save(folder / f"t{t:04d}.png", got[t])})
            block["one_step"] = entries
        if task is not None and task.rollout is not None:
            ro = pred.rollout or []
            if len(ro) != len(task.rollout.actions):
                raise ValueError(
                    f"{name}: episode {ep.id}: {len(ro)} rollout frames, expected {len(task.rollout.actions)}"
                )
            block["rollout"] = [save(folder / f"r{i:02d}.png", f) for i, f in enumerate(ro, start=1)]
        rec["imagination"] = block
    if pred.extra:
        rec["extra"] = pred.extra
    return rec


# --------------------------------------------------------------------------------------------------
# The run


def _load_manifest(
    manifest: Mapping[str, Any] | str | Path | None, dataset_dir: Path, split: str, predictor: Predictor
) -> Mapping[str, Any] | None:
    from lcvn_bench.scoring.manifest import load_manifest, manifest_from_dataset

    if isinstance(manifest, Mapping):
        return manifest
    if manifest is not None:
        return load_manifest(manifest)
    imagines = predictor.imagination_spec() is not None
    needs_gt = predictor.uses_ground_truth or imagines
    try:
        # Without imagination only start frames are needed: read apart (_with_start_frames), so
        # the split's frames are never all in memory.
        return manifest_from_dataset(dataset_dir, split, keep_frames=imagines)
    except UsageError as exc:
        if "without answers" not in str(exc) or needs_gt:
            raise
        return None  # a split without answers: episodes from the dataset rows


def run_predictor(
    predictor: Predictor | str,
    dataset_dir: str | Path,
    split: str,
    out_path: str | Path,
    *,
    manifest: Mapping[str, Any] | str | Path | None = None,
    options: Mapping[str, Any] | None = None,
    train_split: str = "train",
    trained_on: Mapping[str, Any] | None = None,
) -> Path:
    """Run ``predictor`` (an instance, or a registered name built with ``options``) on ``split`` and
    write ``out_path``.

    ``manifest`` is a manifest object or path (required for the oracle and imagination on a split
    published without answers); by default it is built from ``dataset_dir``. Returns ``out_path``.
    ``trained_on``: the training record of a trained model (its checkpoint's); the header's
    ``method.trained_on`` is that, the record of the split ``fit`` reads, an empty record for a
    predictor that learns nothing, or null (unknown).
    """
    if not isinstance(predictor, str) and options:
        raise UsageError("options are for a predictor given by name; build the instance with them")
    if split not in SPLITS:
        raise UsageError(f"unknown split {split!r}", hint=f"use one of {', '.join(SPLITS)}")
    dataset = Path(dataset_dir)
    if not dataset.is_dir():
        raise UsageError(f"dataset directory {dataset} does not exist")
    out = Path(out_path)
    if out.suffix != ".jsonl":
        raise UsageError(f"{out}: the predictions file must end in .jsonl")
    model = create_predictor(predictor, options) if isinstance(predictor, str) else predictor
    from lcvn_bench.scoring import heldout

    train_info: dict[str, Any] | None = None
    record = heldout.empty_record() if model.learns_nothing else trained_on
    if model.needs_training:
        train = load_training(dataset, train_split)
        model.fit(train)
        record = heldout.record_from_dataset(dataset, train_split, [t.id for t in train.trajectories])
        train_info = {
            "split": train_split,
            "n_trajectories": len(train.trajectories),
            "n_skipped": len(train.skipped),
            "skipped_first": [f"{i}: {r}" for i, r in train.skipped[:10]],
        }
    man = _load_manifest(manifest, dataset, split, model)
    if man is not None and man.get("split") != split:
        raise UsageError(f"the manifest is of split {man.get('split')!r}, not {split!r}")
    spec = model.imagination_spec()
    inputs = _manifest_inputs(man, model) if man is not None else public_inputs(dataset, split)
    if man is not None and inputs and all(e.start_frame_jpeg is None for e in inputs):
        inputs = _with_start_frames(inputs, dataset, split)
    model.prepare(inputs)

    frames_root = out.parent / f"{out.stem}.frames"
    if spec is not None:
        from lcvn_bench.scoring.manifest import has_frames

        if man is None or not has_frames(man):
            raise UsageError(
                f"{model.name}: imagination needs the GT frames of {split}", hint="pass --manifest"
            )
        shutil.rmtree(frames_root, ignore_errors=True)  # stale frames of an earlier run must not linger
    cache = _FrameCache(man or {})

    def records() -> Iterator[dict[str, Any]]:
        for ep in track(inputs, total=len(inputs), label=f"{model.name} on {split}"):
            tr = man["trajectories"][ep.trajectory_id] if man is not None else {}
            part = tr.get("track", "both")  # a blind split's navigation / imagination part, or both
            if spec is not None and man is not None:
                # Every episode gets a task, so an imagining predictor is always asked the same way;
                # where the part has nothing to imagine, the task has no queries (and the record
                # no imagination block) but the predictor still gives its own navigation.
                if part == "navigation":
                    task = ImaginationTask(spec=spec, one_step=(), rollout=None)
                else:
                    gt_actions = np.asarray(tr["actions"], dtype=np.float64).reshape(-1, 3)
                    task = imagination_task(
                        cache.get(ep.trajectory_id), gt_actions, spec, man["protocol"]["name"]
                    )
                    if part == "imagination":  # blind split: rollouts only
                        task = dataclasses.replace(task, one_step=())
                ep = dataclasses.replace(ep, imagination=task)
            pred = model.predict(ep)
            if part == "navigation":
                yield {
                    **episode_record(ep, pred, None, frames_root, out.parent, model.name),
                    "imagination": None,
                }
            else:
                yield episode_record(ep, pred, spec, frames_root, out.parent, model.name)

    header = {
        "format": PREDICTIONS_FORMAT,
        "format_version": PREDICTIONS_VERSION,
        "split": split,
        "method": {
            **model.method(),
            "tracks": model.competes_in(),
            "trained_on": heldout.for_header(record, out),
        },
        "imagination": spec.header() if spec is not None else None,
        "extra": {
            "lcvn_bench_version": __version__,
            "baseline": model.name,
            "run": {**model.header_extra(), "train": train_info},
            "manifest_sha256": man.get("sha256") if man is not None else None,
            # where the ground truth lives, relative to this file (so the bytes do not depend on the
            # machine): `lcvn-bench score FILE` then needs no --dataset/--split
            "dataset": os.path.relpath(dataset.absolute(), out.absolute().parent),
        },
    }
    from lcvn_bench.scoring.predictions import write_predictions

    return write_predictions(out, header, records())
