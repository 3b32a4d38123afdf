"""The training split as the baselines learn from it: start-frame poses, actions and instructions.

Read from the exported dataset's ``data/train-*.parquet`` with the dataset's pyarrow-only reader,
without the frame column (the baselines here train on poses and instructions).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa

from lcvn_bench import geometry
from lcvn_bench.errors import StoreError, UsageError
from lcvn_bench.predictors.interface import TrainingSet, TrainingTrajectory

_TRAIN_COLUMNS = ["id", "source", "position_m", "yaw_rad", "instructions"]


def split_files(dataset_dir: str | Path, split: str) -> list[Path]:
    """The Parquet shards ``<dataset_dir>/data/<split>-*-of-*.parquet`` of one split, in order."""
    from lcvn_bench.dataset.rows import shard_files

    return shard_files(dataset_dir, split)


def load_training(dataset_dir: str | Path, split: str = "train") -> TrainingSet:
    """Training trajectories (poses in the start frame, actions, instructions), in id order.

    Read with the dataset's pyarrow-only reader, without the frames column. Rows without poses, with
    fewer than two poses or with non-finite values are skipped and listed in ``TrainingSet.skipped``
    (the run records how many, in the predictions header).
    """
    from lcvn_bench.dataset.rows import iter_export_rows

    if not split_files(dataset_dir, split):
        raise UsageError(
            f"{dataset_dir} has no {split} split (no data/{split}-*.parquet)",
            hint="pass the exported dataset directory (06_dataset of a build) with --dataset",
        )
    out: list[TrainingTrajectory] = []
    skipped: list[tuple[str, str]] = []
    try:
        for row in iter_export_rows(dataset_dir, split, columns=_TRAIN_COLUMNS):
            pos, yaw = row["position_m"], row["yaw_rad"]
            if pos is None or yaw is None:
                skipped.append((row["id"], "no poses"))
                continue
            if len(pos) < 2 or len(pos) != len(yaw):
                skipped.append((row["id"], f"{len(pos)} positions, {len(yaw)} headings (need >= 2, equal)"))
                continue
            xy_w = np.asarray(pos, dtype=np.float64).reshape(-1, 2)
            yaw_w = np.asarray(yaw, dtype=np.float64)
            if not (np.isfinite(xy_w).all() and np.isfinite(yaw_w).all()):
                skipped.append((row["id"], "non-finite pose values"))
                continue
            xy, psi = geometry.to_start_frame(xy_w, yaw_w)
            out.append(
                TrainingTrajectory(
                    id=row["id"],
                    source=row["source"],
                    xy_m=xy,
                    yaw_rad=psi,
                    actions=geometry.agent_actions(xy, psi),
                    instructions={k: v for k, v in (row["instructions"] or {}).items() if v},
                )
            )
    except (OSError, pa.ArrowInvalid) as exc:
        raise StoreError(f"{dataset_dir}: the {split} split is not readable ({exc})") from exc
    if not out:
        raise StoreError(f"{dataset_dir}: the {split} split has no trajectory with usable poses")
    out.sort(key=lambda t: t.id)
    return TrainingSet(tuple(out), tuple(sorted(skipped)), dataset=str(dataset_dir))
