"""ReCon: ``recon_release/*.hdf5``, one trajectory per file, rows at ~4 Hz with no timestamps.

Reads ``images/rgb_left`` ((T,) fixed-length byte strings, each a NUL-padded JPEG), ``jackal/position``
((T, 3), x and y used) and ``jackal/yaw`` ((T,)); every other group (collision, gps, commands,
lidar, thermal) is ignored and never read. Rows become samples at synthetic times k / 4 Hz. Only
rows are read one at a time, so memory stays small. Ids: the file stem.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcvn_bench.errors import SourceError
from lcvn_bench.sources.base import Samples, synthetic_times
from lcvn_bench.sources.custom_bag import frame_spec
from lcvn_bench.sources.specs import RECON_IMAGES, RECON_POSITION, RECON_YAW, SPECS
from lcvn_bench.streams.config import IngestConfig
from lcvn_bench.streams.frames import FrameError, process_compressed

SPEC = SPECS["recon"]


def is_hdf5(path: Path) -> bool:
    """True when the file starts with the HDF5 signature (at offset 0; user blocks are not used)."""
    try:
        with open(path, "rb") as f:
            return f.read(8) == b"\x89HDF\r\n\x1a\n"
    except OSError:
        return False


@dataclass(frozen=True)
class ReconReader:
    name: str = SPEC.name
    yaw_offset_rad: float = SPEC.yaw_offset_rad
    mean_step_m: float = SPEC.mean_step_m
    # the reference id is the bare file stem: the first segment keeps it, later ones add _<i>
    plain_first_id: bool = True

    def id_base(self, path: Path) -> str:
        return Path(path).stem

    def backward_filter(self, config: IngestConfig) -> bool:
        return config.backward_filter and config.recon_backward_filter

    def read(self, path: Path, config: IngestConfig, select: object = None) -> Samples:
        # every frame is decoded (``select`` is a permission to skip some, not a requirement):
        # these frames are small and one per sample
        import h5py

        path = Path(path)
        if not is_hdf5(path):
            raise SourceError(
                f"{path}: not an HDF5 file", hint="re-download it; ReCon ships 1-2 unreadable files"
            )
        spec = frame_spec(config)
        try:
            with h5py.File(path, "r") as f:
                for key in (RECON_IMAGES, RECON_POSITION, RECON_YAW):
                    if key not in f:
                        raise SourceError(f"{path}: dataset '{key}' missing", hint="is this a ReCon file?")
                pos = np.asarray(f[RECON_POSITION][()], dtype=np.float64)
                yaw = np.asarray(f[RECON_YAW][()], dtype=np.float64).reshape(-1)
                images = f[RECON_IMAGES]
                if pos.ndim != 2 or pos.shape[1] < 2:
                    raise SourceError(f"{path}: {RECON_POSITION} has shape {pos.shape}, expected (T, 3)")
                n = min(len(pos), len(yaw), len(images))
                frames: list[bytes | None] = []
                reasons: list[str] = []
                for k in range(n):
                    ok = bool(np.all(np.isfinite(pos[k, :2])) and np.isfinite(yaw[k]))
                    if not ok:
                        frames.append(None)
                        reasons.append("nan_pose")
                        continue
                    row = bytes(images[k]).rstrip(b"\0")
                    try:
                        frames.append(process_compressed(row, spec))
                        reasons.append("")
                    except FrameError:
                        frames.append(None)
                        reasons.append("corrupt_jpeg")
        except OSError as exc:
            raise SourceError(f"{path}: unreadable HDF5 file ({exc})", hint="re-download it") from None
        info = {"native_rate_hz": str(SPEC.native_rate_hz), "rows": str(n)}
        if not (len(pos) == len(yaw) == len(images)):
            info["length_mismatch"] = f"images {len(images)}, position {len(pos)}, yaw {len(yaw)}; used {n}"
        return Samples(
            t_ns=synthetic_times(n, SPEC.native_rate_hz or 4.0),
            xy_m=pos[:n, :2],
            yaw_rad=yaw[:n],
            frames=frames,
            frame_reasons=reasons,
            image_ordinal=np.arange(n),
            step_reasons=[""] * max(n - 1, 0),
            width=spec.width,
            height=spec.height,
            info=info,
            trimmed_rows=max(len(images), len(pos), len(yaw)) - n,
        )


READER = ReconReader()
