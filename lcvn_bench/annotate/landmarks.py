"""Landmarks per frame: an offline colour pass (for worlds with known, distinctly coloured landmarks,
such as the demo world) and a VLM prompt path, both writing the LANDMARKS table; plus the per-segment
summary the prompts, the template drafter and QA use.

The colour pass is generic: it takes any ``{name: (r, g, b)}`` palette. Without one it uses the
demo world's ``LANDMARK_PALETTE`` (imported lazily, only when asked for).
"""

from __future__ import annotations

import io
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from lcvn_bench.annotate import prompts
from lcvn_bench.annotate.backends.base import BackendRequest
from lcvn_bench.annotate.runner import backend_identity, run_batches
from lcvn_bench.annotate.vlm_requests import chunks, rate_hz_of
from lcvn_bench.errors import ConfigError, UsageError
from lcvn_bench.executor import ExecutorConfig
from lcvn_bench.progress import track
from lcvn_bench.tables import (
    LANDMARKS,
    GroupedRows,
    input_digest,
    provenance,
    read_table,
    table_files,
    table_to_trajectories,
    write_table,
)

Palette = Mapping[str, tuple[int, int, int]]


@dataclass(frozen=True)
class ColorConfig:
    # A pixel p matches palette colour c when p is close to the line through c scaled by shading:
    # min over s in [min_shade, max_shade] of |p - s c| <= tolerance. Rendered (and real) surfaces are
    # the base colour times a shading factor (face orientation, distance), so plain RGB distance
    # would miss the darker faces of bright colours.
    tolerance: float = 20.0
    min_shade: float = 0.7  # keeps the dark floor (lit tiles 82, 72, 62) from matching the gray door
    max_shade: float = 1.1
    min_area_px: int = 24  # connected components smaller than this are noise (at 160x120)
    min_area_frac: float = 0.0  # alternatively a fraction of the frame area (the larger of the two wins)
    max_per_name: int = 1  # keep the largest N components of one colour per frame

    def __post_init__(self) -> None:
        if self.tolerance <= 0 or self.min_area_px < 1 or not 0 < self.min_shade <= self.max_shade:
            raise ConfigError("landmarks: need tolerance > 0, min_area_px >= 1, 0 < min_shade <= max_shade")


def demo_palette() -> dict[str, tuple[int, int, int]]:
    """The demo world's landmark palette."""
    try:
        from lcvn_bench.demo.world import LANDMARK_PALETTE
    except ImportError as exc:  # the demo package is part of lcvn-bench; this guards partial installs
        raise UsageError(
            "no palette given and the demo world is not available", hint="pass a palette"
        ) from exc
    return dict(LANDMARK_PALETTE)


def load_palette(path: str | Path) -> dict[str, tuple[int, int, int]]:
    """A palette from a JSON file ``{"red stall": [200, 30, 30], ...}``."""
    import json

    try:
        raw = json.loads(Path(path).read_text())
        pal = {str(k): (int(v[0]), int(v[1]), int(v[2])) for k, v in raw.items()}
    except (OSError, ValueError, TypeError, AttributeError, IndexError, KeyError) as exc:
        raise UsageError(
            f"{path}: not a JSON palette ({exc})", hint='write {"red stall": [200, 30, 30]}'
        ) from exc
    if not pal:
        raise UsageError(f"{path}: the palette is empty")
    return pal


def decode_rgb(jpeg: bytes) -> np.ndarray:
    from PIL import Image

    with Image.open(io.BytesIO(jpeg)) as im:
        return np.asarray(im.convert("RGB"))


_LUT_BITS = 5  # 32 levels per channel: 32768-entry lookup table, finer than JPEG noise matters


def _palette_lut(palette: Palette, config: ColorConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per quantised RGB value: index of the matching palette colour (-1 none) and its residual."""
    q = 1 << _LUT_BITS
    step = 256 // q
    grid = (np.arange(q) * step + step / 2).astype(np.float64)
    px = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), axis=-1).reshape(-1, 3)  # (q^3, 3)
    cols = np.asarray(list(palette.values()), dtype=np.float64)  # (K, 3)
    s = np.clip(
        px @ cols.T / np.maximum((cols**2).sum(1), 1.0), config.min_shade, config.max_shade
    )  # (q^3, K)
    resid = np.linalg.norm(px[:, None, :] - s[..., None] * cols[None], axis=2)
    best = resid.argmin(axis=1)
    r = resid[np.arange(len(px)), best]
    return np.where(r <= config.tolerance, best, -1).astype(np.int16), r.astype(np.float32)


_LUT_CACHE: dict[str, tuple[np.ndarray, np.ndarray]] = {}
_KERNEL = np.ones((3, 3), np.uint8)
_RING = np.ones((7, 7), np.uint8)


def detect_colors(
    rgb: np.ndarray, palette: Palette, config: ColorConfig = ColorConfig()
) -> list[dict[str, Any]]:
    """Palette landmarks visible in one RGB frame (H, W, 3): name, confidence, bbox [x0, y0, x1, y1]."""
    return detect_colors_many([rgb], palette, config)[0]


def _lut_for(palette: Palette, config: ColorConfig) -> tuple[np.ndarray, np.ndarray]:
    key = repr((sorted(palette.items()), config))
    if key not in _LUT_CACHE:
        _LUT_CACHE[key] = _palette_lut(palette, config)
    return _LUT_CACHE[key]


def detect_colors_many(
    frames: Sequence[np.ndarray], palette: Palette, config: ColorConfig = ColorConfig()
) -> list[list[dict[str, Any]]]:
    """``detect_colors`` of each frame, the frames of one size classified in one pass: the palette
    lookup, the black border and the pixel count of each colour per frame are whole-array
    operations (per frame they cost more than the frame: 32x24 frames of the scale store), only the
    colours large enough for a landmark are cut into components frame by frame."""
    import cv2

    lut, resid = _lut_for(palette, config)
    names = list(palette)
    shift = 8 - _LUT_BITS
    out: list[list[dict[str, Any]]] = [[] for _ in frames]
    by_shape: dict[tuple[int, ...], list[int]] = {}
    for n, f in enumerate(frames):
        by_shape.setdefault(f.shape, []).append(n)
    for shape, which in by_shape.items():
        h, w = shape[:2]
        rgb = np.stack([frames[n] for n in which])  # (F, H, W, 3)
        q = rgb >> shift
        code = (
            (q[..., 0].astype(np.int32) << (2 * _LUT_BITS))
            | (q[..., 1].astype(np.int32) << _LUT_BITS)
            | q[..., 2]
        )
        label = lut[code]  # (F, H, W) palette index or -1
        # Next to pure black (a fisheye image's outer ring, letterboxing) interpolation blends any
        # colour towards gray: no detections there.
        black = rgb.max(axis=3) < 24
        for j in np.flatnonzero(black.any(axis=(1, 2))).tolist():
            label[j][cv2.dilate(black[j].astype(np.uint8), _RING) > 0] = -1
        min_area = max(config.min_area_px, int(config.min_area_frac * h * w))
        k_all = len(names)
        frame_of = np.broadcast_to(np.arange(len(which))[:, None, None], label.shape)
        seen = label >= 0
        pairs = frame_of[seen] * k_all + label[seen]
        counts = np.bincount(pairs, minlength=len(which) * k_all).reshape(len(which), k_all)
        # row-major: by frame, then by palette index (the order np.unique gave each frame)
        for j, k in zip(*np.nonzero(counts >= min_area), strict=True):
            # Opening removes the 1-2 px seams where JPEG blends two surfaces (sky + beige wall reads
            # as white).
            mask = cv2.morphologyEx((label[j] == k).astype(np.uint8), cv2.MORPH_OPEN, _KERNEL)
            n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
            comps = sorted(((int(stats[i, cv2.CC_STAT_AREA]), i) for i in range(1, n)), reverse=True)
            for area, i in [c for c in comps if c[0] >= min_area][: config.max_per_name]:
                x, y, bw, bh = (int(v) for v in stats[i, :4])
                d = float(resid[code[j][labels == i]].mean())
                conf = min(1.0, area / (4.0 * min_area)) * (1.0 - 0.5 * d / config.tolerance)
                out[which[j]].append(
                    {"name": names[int(k)], "confidence": round(conf, 3), "bbox": [x, y, x + bw, y + bh]}
                )
    return out


def summarize_landmarks(
    rows: Iterable[Mapping[str, Any]], start: int, stop: int, width: int
) -> list[dict[str, Any]]:
    """Per-segment summary: one entry per name with first/last frame (relative to ``start``), the number
    of frames it is seen in and where it mostly is in view (left / ahead / right)."""
    by_name: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        if start <= r["frame"] < stop:
            by_name.setdefault(r["name"], []).append(r)
    out = []
    for name, rs in by_name.items():
        frames = sorted({int(r["frame"]) - start for r in rs})
        centers = [(r["bbox"][0] + r["bbox"][2]) / 2 / max(width, 1) for r in rs if r.get("bbox")]
        c = float(np.median(centers)) if centers else 0.5
        side = "left" if c < 0.38 else "right" if c > 0.62 else "ahead"
        out.append(
            {
                "name": name,
                "first_frame": frames[0],
                "last_frame": frames[-1],
                "n_frames": len(frames),
                "side": side,
            }
        )
    out.sort(key=lambda d: (d["first_frame"], d["name"]))
    return out


def read_landmark_index(path: str | Path | None) -> GroupedRows | None:
    """LANDMARKS rows by traj_id, held as Arrow columns (``get(traj_id, [])`` gives the rows of one
    trajectory as ``read_landmark_rows`` does); None when no path."""
    if path is None:
        return None
    cols = ["traj_id", "frame", "name", "confidence", "bbox"]
    return GroupedRows(read_table(path, "landmarks", columns=cols), "traj_id")


def landmark_names(index: GroupedRows | None) -> list[str]:
    """The distinct landmark names of an index, sorted."""
    if index is None:
        return []
    import pyarrow.compute as pc

    return sorted(set(pc.unique(index.column("name")).to_pylist()))


def read_landmark_rows(path: str | Path | None) -> dict[str, list[dict[str, Any]]]:
    """LANDMARKS rows grouped by traj_id ({} when no path)."""
    if path is None:
        return {}
    table = read_table(path, "landmarks", columns=["traj_id", "frame", "name", "confidence", "bbox"])
    out: dict[str, list[dict[str, Any]]] = {}
    for r in table.to_pylist():
        out.setdefault(r["traj_id"], []).append(r)
    return out


@dataclass(frozen=True)
class LandmarkConfig:
    method: str = "color"  # "color" or a VLM backend name ("qwen", "openai")
    color: ColorConfig = ColorConfig()
    frame_stride: int = 4  # VLM: look at every N-th frame
    max_frames_per_request: int = 16  # VLM: frames per request
    json_retries: int = 2
    batch_size: int = 4


@dataclass
class LandmarkReport:
    trajectories: int = 0
    frames: int = 0
    rows: int = 0
    failed: list[str] = field(default_factory=list)  # "traj_id: why" for VLM requests that failed
    seconds: float = 0.0
    out_path: str = ""


def landmarks_store(
    store_dir: str | Path,
    out_path: str | Path,
    *,
    config: LandmarkConfig = LandmarkConfig(),
    palette: Palette | None = None,
    backend_options: dict[str, Any] | None = None,
    executor: ExecutorConfig = ExecutorConfig(),
) -> LandmarkReport:
    """Find landmarks in every frame of the trajectory store and write the LANDMARKS table."""
    t0 = time.perf_counter()
    report = LandmarkReport(out_path=str(out_path))
    cols: dict[str, list[Any]] = {n: [] for n in LANDMARKS.names}
    # rows become Arrow tables every _TABLE_ROWS: Python lists of every row grew ~8 KB per trajectory
    done: list[pa.Table] = []

    def flush() -> None:
        if cols["traj_id"]:
            done.append(pa.table(cols, schema=LANDMARKS))
            for v in cols.values():
                v.clear()

    def add(
        traj_id: str,
        frame: int,
        name: str,
        conf: float,
        bbox: list[int] | None,
        method: str,
        model_id: str,
        prompt_hash: str,
    ) -> None:
        for key, val in zip(
            LANDMARKS.names, (traj_id, frame, name, conf, bbox, method, model_id, prompt_hash), strict=True
        ):
            cols[key].append(val)
        if len(cols["traj_id"]) >= _TABLE_ROWS:
            flush()

    parts_dir = _parts_dir(Path(out_path))
    if config.method == "color":
        from lcvn_bench.executor import map_ordered

        pal = dict(palette) if palette is not None else demo_palette()
        files = [Path(f) for f in table_files(store_dir)]
        jobs = [(f, pal, config.color, parts_dir) for f in files]
        for n_traj, n_frames, rows in track(
            map_ordered(_color_file, jobs, executor), total=len(jobs), label="landmarks"
        ):
            report.trajectories += n_traj
            report.frames += n_frames
            for r in rows:
                add(*r)
    else:
        for traj_id, frame, name, model_id, phash in vlm_landmarks(
            store_dir, config, dict(backend_options or {}), executor, report
        ):
            add(traj_id, frame, name, 1.0, None, "vlm", model_id, phash)
    flush()
    table = pa.concat_tables(done) if done else LANDMARKS.empty_table()
    report.rows = table.num_rows
    meta = provenance("landmarks", {"config": config, "palette": palette}, {"store": input_digest(store_dir)})
    write_table(table, out_path, "landmarks", meta)
    if parts_dir.exists():  # the whole table is written: the per-recording checkpoints are spent
        import shutil

        shutil.rmtree(parts_dir, ignore_errors=True)
    report.seconds = round(time.perf_counter() - t0, 3)
    return report


#: Landmark rows gathered as Python values before they become an Arrow table.
_TABLE_ROWS = 4096


def _parts_dir(out_path: Path) -> Path:
    """Per-recording results of an unfinished run (hidden, so never part of a build output)."""
    return out_path.with_name(f".{out_path.name}.parts")


#: frames classified together (a long parent trajectory of full-size frames stays a few MB)
_FRAMES_AT_ONCE = 64


def _color_file(
    job: tuple[Path, dict[str, tuple[int, int, int]], ColorConfig, Path],
) -> tuple[int, int, list[tuple[Any, ...]]]:
    """Colour landmarks of one store part file: (trajectories, frames, rows). The result is kept in
    ``parts_dir`` under a key of the file's content and the config, so an interrupted run resumes
    from the recordings it had finished."""
    import json

    from lcvn_bench.hashing import sha256_file, sha256_json
    from lcvn_bench.tables import atomic_write_bytes

    f, pal, color, parts_dir = job
    key = sha256_json({"file": sha256_file(f), "palette": sorted(pal.items()), "color": repr(color)})
    part = parts_dir / f"{key}.json"
    if part.is_file():
        try:
            done = json.loads(part.read_text(encoding="utf-8"))
            return int(done["trajectories"]), int(done["frames"]), [tuple(r) for r in done["rows"]]
        except (OSError, ValueError, KeyError, TypeError):
            pass  # a damaged checkpoint is redone
    n_traj = n_frames = 0
    rows: list[tuple[Any, ...]] = []
    for traj in table_to_trajectories(read_table(f, "trajectories")):
        n_traj += 1
        n_frames += len(traj.frames_jpeg)
        for a in range(0, len(traj.frames_jpeg), _FRAMES_AT_ONCE):
            block = [decode_rgb(j) for j in traj.frames_jpeg[a : a + _FRAMES_AT_ONCE]]
            for i, dets in enumerate(detect_colors_many(block, pal, color), start=a):
                for det in dets:
                    rows.append(
                        (traj.traj_id, i, det["name"], det["confidence"], det["bbox"], "color", "", "")
                    )
    parts_dir.mkdir(parents=True, exist_ok=True)
    doc = {"trajectories": n_traj, "frames": n_frames, "rows": rows}
    atomic_write_bytes(part, json.dumps(doc, default=_jsonable).encode())
    return n_traj, n_frames, rows


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(type(value).__name__)


# ----------------------------------------------------------------------------------------------------
# The VLM path: requests through a backend; an invalid answer (after the JSON retries) never drops a
# trajectory: landmarks record the failure.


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
            for chunk in chunks(idx, config.max_frames_per_request):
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
                        rate_hz=rate_hz_of(t) / max(1, config.frame_stride),
                    )
                )
    batches = chunks(requests, config.batch_size)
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
