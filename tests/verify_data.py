"""Small tables for the verify tests: two trajectories with tiny JPEG frames, three segments and
draft instructions in three styles, written in the real table formats."""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from PIL import Image

from lcvn_bench.records import MEAN_STEP_M, STYLES, Trajectory
from lcvn_bench.tables import INSTRUCTIONS, SEGMENTS, trajectories_to_table, write_table

SEGMENT_IDS = ("traj_a_0_s0", "traj_a_0_s1", "traj_b_0_s0")


def jpeg(i: int, w: int = 32, h: int = 24) -> bytes:
    rng = np.random.default_rng(i)
    img = (rng.random((h, w, 3)) * 255).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=80)
    return buf.getvalue()


def trajectory(traj_id: str, n: int, turn_at: int | None, seed: int) -> Trajectory:
    """Straight at 0.25 m/step; from ``turn_at`` on, 10 steps of +9 degrees (a 90 degree left)."""
    yaw = np.zeros(n)
    if turn_at is not None:
        for k in range(turn_at, n):
            yaw[k] = math.radians(9.0) * min(k - turn_at + 1, 10)
    xy = np.zeros((n, 2))
    for k in range(1, n):
        xy[k] = xy[k - 1] + 0.25 * np.array([math.cos(yaw[k - 1]), math.sin(yaw[k - 1])])
    return Trajectory(
        traj_id=traj_id,
        source="recon",
        recording_id=f"rec/{traj_id}",
        segment_index=0,
        t_ns=np.arange(n, dtype=np.int64) * 250_000_000,
        xy_m=xy,
        yaw_rad=np.arctan2(np.sin(yaw), np.cos(yaw)),
        frames_jpeg=[jpeg(seed * 100 + k) for k in range(n)],
        width=32,
        height=24,
        step_scale_m=MEAN_STEP_M["recon"],
    )


def write_inputs(root: Path, *, draft_text_set: bool = False) -> dict[str, Path]:
    """Store (a directory of part files), segments and draft instructions under ``root``."""
    store = root / "01_trajectories"
    write_table(
        trajectories_to_table([trajectory("traj_a_0", 24, 12, 1)]),
        store / "recon" / "a.parquet",
        "trajectories",
    )
    write_table(
        trajectories_to_table([trajectory("traj_b_0", 20, None, 2)]),
        store / "recon" / "b.parquet",
        "trajectories",
    )
    segs = [
        {"segment_id": "traj_a_0_s0", "traj_id": "traj_a_0", "start": 0, "stop": 12},
        {"segment_id": "traj_a_0_s1", "traj_id": "traj_a_0", "start": 12, "stop": 24},
        {"segment_id": "traj_b_0_s0", "traj_id": "traj_b_0", "start": 0, "stop": 20},
    ]
    for s in segs:
        s.update(
            source="recon",
            recording_id=f"rec/{s['traj_id']}",
            method="heuristic",
            model_id="",
            prompt_hash="",
            reason="turn",
        )
    seg_path = write_table(
        pa.Table.from_pylist(segs, schema=SEGMENTS), root / "02_segments" / "segments.parquet", "segments"
    )
    ins_path = write_table(
        instructions_table(draft_text_set=draft_text_set),
        root / "03_drafts" / "instructions.parquet",
        "instructions",
    )
    return {"store": store, "segments": seg_path, "instructions": ins_path}


def draft_row(segment_id: str, style: str, text: str, *, inputs: str = "v1", **extra: Any) -> dict[str, Any]:
    row = {
        "segment_id": segment_id,
        "style": style,
        "text": text,
        "status": "draft",
        "producer": "template",
        "model_id": "template-v1",
        "prompt_hash": "p1",
        "inputs_hash": f"{inputs}-{segment_id}-{style}",
        "draft_text": None,
        "qa_flags": [],
        "raw_output": None,
        "reviewer": None,
        "updated_at": "2026-01-01T00:00:00Z",
    }
    row.update(extra)
    return row


def instructions_rows(*, draft_text_set: bool = False, version: str = "v1") -> list[dict[str, Any]]:
    rows = []
    for sid in SEGMENT_IDS:
        for style in STYLES:
            text = f"{style} draft {version} for {sid}"
            flags = ["no_landmark"] if style == "landmark" and sid.endswith("s1") else []
            rows.append(
                draft_row(
                    sid,
                    style,
                    text,
                    inputs=version,
                    qa_flags=flags,
                    draft_text=text if draft_text_set else None,
                )
            )
    return rows


def instructions_table(**kw: Any) -> pa.Table:
    return pa.Table.from_pylist(instructions_rows(**kw), schema=INSTRUCTIONS)


def choice(style: str, verdict: str) -> dict[str, Any]:
    return {
        "from_name": f"verdict_{style}",
        "to_name": f"qa_{style}",
        "type": "choices",
        "value": {"choices": [verdict]},
    }


def textarea(style: str, text: str) -> dict[str, Any]:
    return {
        "from_name": f"text_{style}",
        "to_name": f"qa_{style}",
        "type": "textarea",
        "value": {"text": [text]},
    }
