"""A tiny exported dataset (the DATASET schema, data/<split>-*.parquet) for the baseline and
leaderboard tests, written with the project's own table writer, plus a check that it reads back."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pyarrow as pa
from PIL import Image

from lcvn_bench import geometry
from lcvn_bench.records import MEAN_STEP_M
from lcvn_bench.tables import DATASET, write_table

VERBS = ["walk", "go", "head", "move", "drive", "roll"]
PLACES = ["red stall", "gray door", "green tree", "blue bench", "yellow sign", "brown crate", "white cabinet"]
TURNS = ["left", "right", "straight"]


def _jpeg(seed: int, t: int, w: int = 40, h: int = 30) -> bytes:
    rng = np.random.default_rng(seed * 1000 + t)
    base = rng.integers(0, 255, size=3)
    img = np.clip(base + rng.integers(-20, 20, size=(h, w, 3)), 0, 255).astype(np.uint8)
    img[:, (t * 3) % w] = 255  # a bright stripe that moves with t, so consecutive frames differ
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=90)
    return buf.getvalue()


def _pose_track(rng: np.random.Generator, n: int, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """World-frame poses: a random start pose, then forward steps with a gentle random turn rate."""
    actions = np.zeros((n - 1, 3))
    actions[:, 0] = step_m * rng.uniform(0.6, 1.4, size=n - 1)
    actions[:, 1] = step_m * rng.normal(0, 0.05, size=n - 1)
    actions[:, 2] = rng.normal(rng.normal(0, 0.1), 0.05, size=n - 1)
    start = rng.uniform(-50, 50, size=2)
    return geometry.integrate_actions(actions, start, float(rng.uniform(-np.pi, np.pi)))


def instruction(i: int, style: str) -> str:
    verb, place, turn = VERBS[i % len(VERBS)], PLACES[(i * 3) % len(PLACES)], TURNS[(i * 5) % len(TURNS)]
    if style == "concise":
        return f"{verb} {turn} for {3 + i % 7} steps"
    if style == "intricate":
        return f"{verb} past the people near the {place}, keep {turn} and stop after {4 + i % 5} metres"
    return f"{verb} to the {place} and stop beside it on the {turn}"


def rows(split: str, specs: list[tuple[str, int]], first: int, *, answers: bool = True) -> list[dict]:
    """One row per (source, T) spec; trajectory i of the whole fixture uses seed ``first + k``."""
    out = []
    for k, (source, n) in enumerate(specs):
        i = first + k
        rng = np.random.default_rng(i)
        xy, yaw = _pose_track(rng, n, MEAN_STEP_M[source])
        frames = [_jpeg(i, t) for t in range(n if answers else 1)]
        out.append(
            {
                "id": f"{source}_traj{i:03d}_s0",
                "source": source,
                "recording_id": f"{source}/rec{i:03d}",
                "split": split,
                "parent_traj_id": f"{source}_traj{i:03d}",
                "segment_start": 0,
                "frames": [{"bytes": f, "path": None} for f in frames],
                "position_m": xy.tolist() if answers else None,
                "yaw_rad": yaw.tolist() if answers else None,
                "delta": geometry.world_deltas(xy, yaw).tolist() if answers else None,
                "step_scale_m": MEAN_STEP_M[source],
                "instructions": {s: instruction(i, s) for s in ("concise", "intricate", "landmark")},
                "instruction_status": {s: "accepted" for s in ("concise", "intricate", "landmark")},
                "instruction_producer": {s: "template" for s in ("concise", "intricate", "landmark")},
                "qa_flags": {s: [] for s in ("concise", "intricate", "landmark")},
            }
        )
    return out


TRAIN = [("go_stanford", 12), ("go_stanford", 9), ("go_stanford", 15), ("recon", 10), ("recon", 14)]
VAL_SEEN = [("go_stanford", 13), ("recon", 7), ("recon", 11)]
VAL_UNSEEN = [("tartan_drive", 12), ("tartan_drive", 6)]


def write_split(root: Path, split: str, data: list[dict]) -> Path:
    path = root / "data" / f"{split}-00000-of-00001.parquet"
    write_table(pa.Table.from_pylist(data, schema=DATASET), path, "dataset")
    return path


def make_dataset(root: Path, *, test_without_answers: bool = False) -> Path:
    """Writes train / val_seen / val_unseen (and a test split without answers if asked)."""
    write_split(root, "train", rows("train", TRAIN, 0))
    write_split(root, "val_seen", rows("val_seen", VAL_SEEN, 100))
    write_split(root, "val_unseen", rows("val_unseen", VAL_UNSEEN, 200))
    if test_without_answers:
        write_split(root, "test", rows("test", [("recon", 8), ("tartan_drive", 9)], 300, answers=False))
    return root


def test_fixture_reads_back_through_the_manifest(tmp_path: Path) -> None:
    from lcvn_bench.scoring.manifest import manifest_from_dataset

    make_dataset(tmp_path)
    m = manifest_from_dataset(tmp_path, "val_seen")
    assert m["n_episodes"] == 3 * len(VAL_SEEN)
    assert set(m["mean_step_m"]) == {"go_stanford", "recon"}
