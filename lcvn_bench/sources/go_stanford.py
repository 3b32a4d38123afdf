"""GO Stanford: already-processed folders ``<traj>/<i>.jpg`` + ``traj_data.pkl`` (no timestamps).

The pickle is downloaded data, so it is loaded with a restricted unpickler that builds only numpy
arrays and plain builtins (no code can run). ``position`` is (T, 2); ``yaw`` is (T,) or (T, 1).
A folder without ``traj_data.pkl`` is reported and skipped. Ids: the folder name.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcvn_bench.errors import SourceError
from lcvn_bench.lcvnfmt.common import frame_files
from lcvn_bench.safepickle import safe_load
from lcvn_bench.sources.base import Samples, synthetic_times
from lcvn_bench.sources.custom_bag import frame_spec
from lcvn_bench.sources.specs import SPECS, TRAJ_PICKLE
from lcvn_bench.streams.config import IngestConfig
from lcvn_bench.streams.frames import FrameError, process_compressed

SPEC = SPECS["go_stanford"]


@dataclass(frozen=True)
class GoStanfordReader:
    name: str = SPEC.name
    yaw_offset_rad: float = SPEC.yaw_offset_rad
    mean_step_m: float = SPEC.mean_step_m
    # the reference id is the bare folder name: the first segment keeps it, later ones add _<i>
    plain_first_id: bool = True

    def id_base(self, path: Path) -> str:
        return Path(path).name

    def backward_filter(self, config: IngestConfig) -> bool:
        return config.backward_filter

    def read(self, path: Path, config: IngestConfig, select: object = None) -> Samples:
        # every frame is decoded (``select`` is a permission to skip some, not a requirement):
        # these frames are small and one per sample
        folder = Path(path)
        pkl = folder / TRAJ_PICKLE
        if not pkl.is_file():
            raise SourceError(
                f"{folder}: no {TRAJ_PICKLE} next to the frames", hint="folder skipped; re-extract it"
            )
        data = safe_load(pkl)  # SourceError naming the file for a forbidden global or a corrupt pickle
        if not isinstance(data, dict) or "position" not in data or "yaw" not in data:
            raise SourceError(f"{pkl}: expected a dict with 'position' and 'yaw'")
        try:
            pos = np.asarray(data["position"], dtype=np.float64)
            yaw = np.asarray(data["yaw"], dtype=np.float64)
        except (TypeError, ValueError, OverflowError) as exc:
            raise SourceError(f"{pkl}: 'position' / 'yaw' are not numeric arrays ({exc})") from None
        if yaw.ndim == 2 and yaw.shape[1] == 1:
            yaw = yaw[:, 0]  # some folders store yaw as (T, 1)
        if pos.ndim != 2 or pos.shape[1] != 2 or yaw.ndim != 1:
            raise SourceError(
                f"{pkl}: position {pos.shape} / yaw {yaw.shape}, expected (T, 2) / (T,) or (T, 1)"
            )
        by_index = frame_files(folder)  # the one frame-name rule (ASCII digits, lcvnfmt's regex)
        files = list(by_index.values())
        n = min(len(pos), len(yaw))
        spec = frame_spec(config)
        frames: list[bytes | None] = []
        reasons: list[str] = []
        for k in range(n):
            if not (np.all(np.isfinite(pos[k])) and np.isfinite(yaw[k])):
                frames.append(None)
                reasons.append("nan_pose")
                continue
            if k not in by_index:
                frames.append(None)
                reasons.append("missing_frame")
                continue
            try:
                frames.append(process_compressed(by_index[k].read_bytes(), spec))
                reasons.append("")
            except FrameError:
                frames.append(None)
                reasons.append("corrupt_jpeg")
        info = {"native_rate_hz": str(SPEC.native_rate_hz)}
        if not (len(pos) == len(yaw) == len(files)):
            info["length_mismatch"] = f"frames {len(files)}, position {len(pos)}, yaw {len(yaw)}; used {n}"
        return Samples(
            t_ns=synthetic_times(n, SPEC.native_rate_hz or 4.0),
            xy_m=pos[:n],
            yaw_rad=yaw[:n],
            frames=frames,
            frame_reasons=reasons,
            image_ordinal=np.arange(n),
            step_reasons=[""] * max(n - 1, 0),
            width=spec.width,
            height=spec.height,
            info=info,
            trimmed_rows=max(len(files), len(pos), len(yaw)) - n,
        )


READER = GoStanfordReader()
