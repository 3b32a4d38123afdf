"""How much a model must use the action and the instruction on a built dataset.

    .venv/bin/python benchmarks/demo_route_stats.py work/demo-train/06_dataset [--splits train,val_seen]

Per split, from the exported trajectories (agent-frame actions between consecutive frames):

- turning steps: the share of steps with |dyaw| above 0.05 rad (and 0.15 rad);
- speed: mean and sd of the step length, and the share of steps whose length differs from the
  previous step's by more than 20 % (a copy of the last motion is then wrong);
- start twins: pairs of trajectories of one recording whose start frames look the same (mean
  absolute difference of 16x12 grey thumbnails under ``--twin-mae``, out of 255). For those pairs,
  "part ways" counts the pairs whose endpoints (in the shared start frame) are more than
  ``--apart-m`` apart: from the start frame alone the two cannot be told apart, only the
  instruction can. Reported: the twin pairs, the share that part ways, and the share of those whose
  instructions differ.
"""

from __future__ import annotations

import argparse
import io
import itertools
from collections import defaultdict

import numpy as np
from PIL import Image

from lcvn_bench import geometry
from lcvn_bench.dataset.rows import iter_export_rows


def thumb(frame: object) -> np.ndarray:
    data = frame.get("bytes") if isinstance(frame, dict) else frame
    with Image.open(io.BytesIO(data)) as im:  # type: ignore[arg-type]
        return np.asarray(im.convert("L").resize((16, 12), Image.BILINEAR), dtype=np.float32)


def split_stats(dataset: str, split: str, twin_mae: float, apart_m: float) -> dict[str, float]:
    steps, lengths = [], []
    by_recording: dict[str, list[tuple[np.ndarray, np.ndarray, str]]] = defaultdict(list)
    n = 0
    cols = ["id", "recording_id", "frames", "position_m", "yaw_rad", "instructions"]
    for row in iter_export_rows(dataset, split, columns=cols):
        if row["position_m"] is None or not row["frames"]:
            continue
        n += 1
        xy, psi = geometry.to_start_frame(
            np.asarray(row["position_m"]).reshape(-1, 2), np.asarray(row["yaw_rad"])
        )
        acts = geometry.agent_actions(xy, psi)
        steps.append(acts)
        lengths.append(len(acts))
        text = next((v for v in (row["instructions"] or {}).values() if v), "")
        by_recording[str(row["recording_id"])].append((thumb(row["frames"][0]), xy[-1], text))
    a = np.concatenate(steps)
    dist = np.linalg.norm(a[:, :2], axis=1)
    change = []
    for s in steps:
        d = np.linalg.norm(s[:, :2], axis=1)
        change.append(np.abs(np.diff(d)) > 0.2 * np.maximum(d[:-1], 1e-6))
    twins = apart = differ = 0
    for items in by_recording.values():
        for (ta, ea, xa), (tb, eb, xb) in itertools.combinations(items, 2):
            if float(np.abs(ta - tb).mean()) < twin_mae:
                twins += 1
                if float(np.linalg.norm(ea - eb)) > apart_m:
                    apart += 1
                    differ += xa != xb
    return {
        "trajectories": n,
        "steps": len(a),
        "median_steps": float(np.median(lengths)),
        "turning_0.05rad": float((np.abs(a[:, 2]) > 0.05).mean()),
        "turning_0.15rad": float((np.abs(a[:, 2]) > 0.15).mean()),
        "step_m_mean": float(dist.mean()),
        "step_m_sd": float(dist.std()),
        "speed_changes_20pct": float(np.concatenate(change).mean()),
        "start_twin_pairs": twins,
        "twins_part_ways": apart / twins if twins else float("nan"),
        "parting_with_other_instruction": differ / apart if apart else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("--splits", default="train,val_seen,val_unseen")
    ap.add_argument("--twin-mae", type=float, default=6.0)
    ap.add_argument("--apart-m", type=float, default=1.0)
    args = ap.parse_args()
    for split in args.splits.split(","):
        s = split_stats(args.dataset, split, args.twin_mae, args.apart_m)
        print(
            split
            + ": "
            + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in s.items())
        )


if __name__ == "__main__":
    main()
