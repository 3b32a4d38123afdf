"""HDF5 files (ReCon) and frame folders (GO Stanford) for ``inspect``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import SourceError
from lcvn_bench.inspection.model import DatasetInfo, RecordingInfo
from lcvn_bench.lcvnfmt.common import frame_files, frame_index
from lcvn_bench.sources.specs import (
    RECON_IMAGES,
    RECON_POSITION,
    RECON_YAW,
    SPECS,
    TRAJ_PICKLE,
)

# --------------------------------------------------------------------------------------------------
# HDF5 and frame folders


def inspect_hdf5(path: Path, info: RecordingInfo) -> None:
    import h5py

    try:
        is_h5 = h5py.is_hdf5(str(path))
    except OSError:
        is_h5 = False
    if not is_h5:
        raise SourceError(
            f"{path}: not an HDF5 file (no HDF5 signature)", hint="check the file type or re-copy it"
        )
    try:
        with h5py.File(path, "r") as f:
            info.format = f"HDF5 (libver {f.libver[0]})"

            def visit(name: str, obj: Any) -> None:
                if isinstance(obj, h5py.Dataset):
                    info.datasets.append(
                        DatasetInfo(
                            name=name,
                            shape=[int(s) for s in obj.shape],
                            dtype=str(obj.dtype),
                            compression=obj.compression,
                            chunks=list(obj.chunks) if obj.chunks else None,
                        )
                    )
                else:
                    info.groups.append(name)

            f.visititems(visit)
    except OSError as exc:
        raise SourceError(f"{path}: truncated or damaged HDF5 file ({exc})", hint="re-copy it") from None
    comp = sorted({d.compression for d in info.datasets if d.compression})
    info.compression = "+".join(comp) if comp else "none"
    by_name = {d.name: d for d in info.datasets}
    img = by_name.get(RECON_IMAGES)
    info.message_count = img.shape[0] if img and img.shape else 0
    rate = SPECS["recon"].native_rate_hz or 4.0
    if info.message_count:
        info.duration_s = round(info.message_count / rate, 3)


def check_recon_spec(info: RecordingInfo) -> None:
    by_name = {d.name: d for d in info.datasets}
    rows: dict[str, int] = {}
    for name, ok_shapes in (
        (RECON_IMAGES, "(T,) fixed-length bytes"),
        (RECON_POSITION, "(T,3) float64"),
        (RECON_YAW, "(T,) float64"),
    ):
        d = by_name.get(name)
        if d is None:
            info.problems.append(f"dataset {name} missing; ReCon files hold {name} {ok_shapes}")
            continue
        if not d.shape:
            info.problems.append(f"dataset {name} is a scalar, expected {ok_shapes}")
            continue
        rows[name] = d.shape[0]
        info.checks.append(f"{name}: {d.dtype} {tuple(d.shape)}")
        if name == RECON_IMAGES and not d.dtype.startswith("|S"):
            info.problems.append(
                f"{name} has dtype {d.dtype}, expected fixed-length bytes S<n> (JPEG per row)"
            )
    if len(set(rows.values())) > 1:
        info.problems.append(f"row counts differ: {rows}")
    info.checks.append("no timestamps: rows are ~4 Hz (duration = rows / 4)")


def inspect_frames(path: Path, info: RecordingInfo) -> None:
    from lcvn_bench.safepickle import safe_load

    jpgs = [p for p in path.iterdir() if p.suffix.lower() == ".jpg"]
    ints = frame_files(path)
    info.frames = len(ints)
    info.message_count = len(ints)
    info.format = "frame folder (<i>.jpg + traj_data.pkl)"
    odd = sorted(p.name for p in jpgs if frame_index(p.name) is None)
    if odd:
        info.problems.append(f"{len(odd)} .jpg files not named <int>.jpg (e.g. {odd[0]!a})")
    idx = list(ints)
    if idx and idx != list(range(len(idx))):
        info.problems.append(f"frame numbers are not 0..{len(idx) - 1} without gaps")
    rate = SPECS["go_stanford"].native_rate_hz or 4.0
    if info.frames:
        info.duration_s = round(info.frames / rate, 3)
    pkl = path / TRAJ_PICKLE
    if not pkl.is_file():
        info.problems.append(f"no {TRAJ_PICKLE}: poses missing, the folder cannot be used")
        return
    data = safe_load(pkl)
    if not isinstance(data, dict):
        info.problems.append(f"{TRAJ_PICKLE} holds a {type(data).__name__}, expected a dict")
        return
    for k, v in data.items():
        if isinstance(v, np.ndarray):
            info.pickle_keys[str(k)] = f"{v.dtype} {tuple(v.shape)}"
        elif isinstance(v, str):
            info.pickle_keys[str(k)] = f"str ({len(v)} chars)"
        else:
            info.pickle_keys[str(k)] = type(v).__name__
    pos, yaw = data.get("position"), data.get("yaw")
    if isinstance(pos, np.ndarray) and pos.ndim == 2 and pos.shape[1] == 2:
        info.checks.append(f"position {pos.dtype} {pos.shape}")
        if pos.shape[0] != len(ints):
            info.problems.append(f"{pos.shape[0]} poses for {len(ints)} frames")
    else:
        info.problems.append("'position' is missing or not a (T,2) array")
    if (
        isinstance(yaw, np.ndarray)
        and isinstance(pos, np.ndarray)
        and yaw.shape in ((len(pos),), (len(pos), 1))
    ):
        info.checks.append(f"yaw {yaw.dtype} {yaw.shape}")
    else:
        info.problems.append("'yaw' is missing or not (T,) / (T,1) like 'position'")
