"""A tiny synthetic build (trajectory store, segments, instructions) in the real table formats.

Used by the tests of splits, export and show, and handy for trying the export without raw data.
Frames are small real JPEGs (PIL), poses a smooth path with a turn and a stop.
"""

from __future__ import annotations

import io
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa

from lcvn_bench.hashing import sha256_bytes
from lcvn_bench.records import MEAN_STEP_M, SOURCES, STYLES, Trajectory
from lcvn_bench.tables import INSTRUCTIONS, SEGMENTS, trajectories_to_table, write_table


def _jpeg(rgb: tuple[int, int, int], w: int = 32, h: int = 24, code: int | None = None) -> bytes:
    """A flat-colour frame; ``code`` (0..65535) is drawn as two rows of 8 black/white 4x4 blocks,
    so frames of two trajectories never share their bytes (close colours can encode alike)."""
    from PIL import Image

    img = Image.new("RGB", (w, h), rgb)
    if code is not None:
        for bit in range(16):
            on = (code >> bit) & 1
            x, y = 4 * (bit % 8), 4 * (bit // 8)
            img.paste((255, 255, 255) if on else (0, 0, 0), (x, y, x + 4, y + 4))
    buf = io.BytesIO()
    img.save(buf, format="JPEG", quality=90)
    return buf.getvalue()


def make_trajectory(traj_id: str, source: str, recording_id: str, n: int, seed: int) -> Trajectory:
    rng = np.random.default_rng(seed)
    step = MEAN_STEP_M.get(source, 0.25)
    turn = np.where(np.arange(n) > n // 2, 0.15, 0.0) * (1 if seed % 2 else -1)
    yaw = np.cumsum(turn) + rng.uniform(-np.pi, np.pi)
    speed = np.full(n, step)
    speed[n // 3 : n // 3 + 2] = 0.0  # a stop
    xy = np.cumsum(np.stack([np.cos(yaw) * speed, np.sin(yaw) * speed], axis=1), axis=0) + rng.normal(0, 5, 2)
    # the seed drawn in every frame: no two trajectories share a frame (the export's leak check
    # would take a shared one for a published private frame)
    frames = [_jpeg((int(20 + 7 * i) % 256, (seed * 37) % 256, 120), code=seed) for i in range(n)]
    return Trajectory(
        traj_id=traj_id,
        source=source,
        recording_id=recording_id,
        segment_index=int(traj_id.rsplit("_", 1)[-1]),
        t_ns=np.arange(n, dtype=np.int64) * 250_000_000,
        xy_m=xy,
        yaw_rad=np.arctan2(np.sin(yaw), np.cos(yaw)),
        frames_jpeg=frames,
        width=32,
        height=24,
        step_scale_m=step,
    )


def write_synthetic_build(
    root: str | Path,
    recordings: Iterable[tuple[str, str, int]] | None = None,
    *,
    statuses: tuple[str, ...] = ("draft",),
    frames_per_traj: int = 9,
) -> dict[str, Path]:
    """Write store/ (one part per recording), segments.parquet and instructions.parquet under ``root``.

    ``recordings``: (source, recording_id, number of processed trajectories); each trajectory is cut
    into two segments. Instruction statuses cycle through ``statuses``.
    """
    root = Path(root)
    if recordings is None:
        recordings = [(src, f"{src}/rec{k}", 1 + k % 2) for src in SOURCES for k in range(4)]
    segs: list[dict[str, object]] = []
    ins: list[dict[str, object]] = []
    seed = 0
    for src, rec, n_traj in recordings:
        trajs = []
        for j in range(n_traj):
            tid = f"{src}_{rec.replace('/', '_')}_{j}"
            trajs.append(make_trajectory(tid, src, rec, frames_per_traj, seed))
            seed += 1
        write_table(
            trajectories_to_table(trajs),
            root / "store" / src / f"{rec.replace('/', '_')}.parquet",
            "trajectories",
        )
        for t in trajs:
            half = len(t) // 2
            for k, (a, b) in enumerate(((0, half + 1), (half, len(t)))):
                sid = f"{t.traj_id}_s{k}"
                segs.append(
                    dict(
                        segment_id=sid,
                        traj_id=t.traj_id,
                        source=src,
                        recording_id=rec,
                        start=a,
                        stop=b,
                        method="heuristic",
                        model_id="",
                        prompt_hash="",
                        reason="test",
                    )
                )
                for si, style in enumerate(STYLES):
                    st = statuses[(len(ins) + si) % len(statuses)]
                    ins.append(
                        dict(
                            segment_id=sid,
                            style=style,
                            # no segment id in the text: ids number the segments of a trajectory
                            text=f"{style} instruction for path {sha256_bytes(sid.encode())[:8]}",
                            status=st,
                            producer="human" if st == "edited" else "template",
                            model_id="",
                            prompt_hash="",
                            inputs_hash="",
                            draft_text=f"{style} draft",
                            qa_flags=["short"] if si == 2 else [],
                            raw_output=None,
                            reviewer=None,
                            updated_at="2026-01-01T00:00:00Z",
                        )
                    )
    write_table(pa.Table.from_pylist(segs, schema=SEGMENTS), root / "segments.parquet", "segments")
    write_table(pa.Table.from_pylist(ins, schema=INSTRUCTIONS), root / "instructions.parquet", "instructions")
    return {
        "store": root / "store",
        "segments": root / "segments.parquet",
        "instructions": root / "instructions.parquet",
    }


def _frame_bank(size: tuple[int, int], texture: float = 0.0, n_yaw: int = 24) -> list[list[bytes]]:
    """JPEG views per heading bin (rows) and distance to a box landmark (columns), drawn once.

    ``texture``: Gaussian pixel noise (grey levels) added before encoding, so that frames compress
    like camera images (~5 KB at 160x120 with 8) rather than flat drawings (~1.4 KB).
    """
    from lcvn_bench.annotate.synthetic import BoxLandmark, draw_frames
    from lcvn_bench.demo.world import LANDMARK_PALETTE

    names = list(LANDMARK_PALETTE)
    bank = []
    for k in range(n_yaw):
        yaw = -np.pi + 2 * np.pi * k / n_yaw
        lm = BoxLandmark(names[k % len(names)], LANDMARK_PALETTE[names[k % len(names)]], 0.0, 0.0)
        # Camera 3..12 m behind the landmark, looking at it: the box grows as the walk goes on.
        dist = np.linspace(12.0, 3.0, 6)
        xy = np.stack([-np.cos(yaw) * dist, -np.sin(yaw) * dist], axis=1)
        views = draw_frames(xy, np.full(len(dist), yaw), [lm], size=size)
        if texture > 0:
            views = [_textured(v, texture, seed=k * 100 + i) for i, v in enumerate(views)]
        bank.append(views)
    return bank


def _textured(jpeg: bytes, sigma: float, seed: int) -> bytes:
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(jpeg)).convert("RGB"), dtype=np.float64)
    rgb += np.random.default_rng(seed).normal(0.0, sigma, rgb.shape)
    buf = io.BytesIO()
    Image.fromarray(np.clip(rgb, 0, 255).astype(np.uint8)).save(buf, format="JPEG", quality=90)
    return buf.getvalue()


def _decoded(jpeg: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    if img is None:  # pragma: no cover - the bank's own JPEGs
        raise ValueError("a frame of the picture bank does not decode")
    return np.asarray(img)


#: Magenta blocks of the band that makes each scale-store frame its own view: 8 across, 1/4 of the
#: height, (r, 0, b) with r and b drawn from 128-255. Two frames' 16x16 thumbnails then differ by
#: ~7 levels on average (the leak check's threshold for "the same view" is 2), and the blocks lie
#: far from every palette colour's line (grey or white blocks were found as the gray door or the
#: white cabinet by the colour pass: 624k landmark rows at 10k trajectories instead of ~68k).
BAND_BLOCKS = 8


def _stamped(picture: np.ndarray, rng: np.random.Generator) -> bytes:
    h, w = picture.shape[:2]
    img = picture.copy()
    red_blue = rng.integers(128, 256, (BAND_BLOCKS, 2)).astype(np.uint8)
    bgr = np.zeros((BAND_BLOCKS, 3), np.uint8)
    bgr[:, 0], bgr[:, 2] = red_blue[:, 1], red_blue[:, 0]
    img[h - max(1, h // 4) :] = np.repeat(bgr, -(-w // BAND_BLOCKS), axis=0)[:w]
    _, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])  # any uint8 BGR array encodes
    return buf.tobytes()


def write_scale_store(
    store_dir: str | Path,
    n_trajectories: int,
    *,
    frames_per_traj: int = 36,
    size: tuple[int, int] = (32, 24),
    per_recording: int = 16,
    seed: int = 0,
    texture: float = 0.0,
) -> dict[str, int]:
    """A trajectory store of ``n_trajectories`` in the real table format, for scale tests and benchmarks.

    Like an ingested store: one part file per recording (``per_recording`` processed trajectories
    each), spread over all sources, 4 Hz poses with straight runs, one or two turns and a stop, and
    real JPEG frames (``size``) that show a coloured box landmark the colour pass can find. Frames come
    from a small bank of pictures drawn once (by heading and distance), so generating 40,000
    trajectories takes a minute, not the hours that drawing 1.4 M scenes would; each frame then gets
    its own band of magenta blocks along the bottom and each trajectory its own origin, because a
    release withholds a test segment whose views or positions repeat another's (``leakcheck``), and
    with repeated pictures and origins no test segment could be published.
    """
    from lcvn_bench.records import SOURCES

    store_dir = Path(store_dir)
    bank = [[_decoded(v) for v in views] for views in _frame_bank(size, texture)]
    rng = np.random.default_rng(seed)
    n_rec = -(-n_trajectories // per_recording)
    written = frames = 0
    for r in range(n_rec):
        src = SOURCES[r % len(SOURCES)]
        rec = f"{src}/scale{r:06d}"
        step = MEAN_STEP_M.get(src, 0.25)
        trajs = []
        for j in range(min(per_recording, n_trajectories - written)):
            n = int(frames_per_traj + rng.integers(-frames_per_traj // 4, frames_per_traj // 4 + 1))
            turn = np.zeros(n)
            for _ in range(int(rng.integers(1, 3))):
                at, sign = int(rng.integers(n // 5, 4 * n // 5)), rng.choice([-1.0, 1.0])
                turn[at : at + 4] += sign * np.radians(rng.uniform(60, 100)) / 4
            yaw = np.cumsum(turn) + rng.uniform(-np.pi, np.pi)
            speed = np.full(n, step)
            speed[0] = 0.0
            speed[-3:] = 0.0  # the stop
            xy = np.cumsum(np.stack([np.cos(yaw) * speed, np.sin(yaw) * speed], axis=1), axis=0)
            xy += rng.uniform(-1000.0, 1000.0, 2)  # its own place: no two share a position
            yaw = np.arctan2(np.sin(yaw), np.cos(yaw))
            bins = ((yaw + np.pi) / (2 * np.pi) * len(bank)).astype(int) % len(bank)
            near = np.minimum(np.arange(n) * len(bank[0]) // n, len(bank[0]) - 1)
            trajs.append(
                Trajectory(
                    traj_id=f"{src}_scale{r:06d}_{j}",
                    source=src,
                    recording_id=rec,
                    segment_index=j,
                    t_ns=np.arange(n, dtype=np.int64) * 250_000_000,
                    xy_m=xy,
                    yaw_rad=yaw,
                    frames_jpeg=[_stamped(bank[b][d], rng) for b, d in zip(bins, near, strict=True)],
                    width=size[0],
                    height=size[1],
                    step_scale_m=step,
                )
            )
            frames += n
        written += len(trajs)
        write_table(
            trajectories_to_table(trajs), store_dir / src / f"{rec.replace('/', '_')}.parquet", "trajectories"
        )
    return {"trajectories": written, "recordings": n_rec, "frames": frames}


def write_scale_cuts(store_dir: str | Path, segments_path: str | Path, landmarks_path: str | Path) -> int:
    """Segments and landmarks of a scale store without running those stages: one segment per
    trajectory (all its frames) and a palette landmark every 4th frame. For measuring the later
    stages at sizes where segmenting and colour detection would take most of the time."""
    import pyarrow.parquet as pq

    from lcvn_bench.demo.world import LANDMARK_PALETTE
    from lcvn_bench.tables import LANDMARKS, table_files

    names = list(LANDMARK_PALETTE)
    segs: list[dict[str, object]] = []
    lms: dict[str, list[object]] = {n: [] for n in LANDMARKS.names}
    for f in table_files(store_dir):
        part = pq.read_table(f, columns=["traj_id", "source", "recording_id", "t_ns"]).to_pylist()
        for k, r in enumerate(part):
            n_frames = len(r["t_ns"])
            segs.append(
                dict(
                    segment_id=f"{r['traj_id']}_s0",
                    traj_id=r["traj_id"],
                    source=r["source"],
                    recording_id=r["recording_id"],
                    start=0,
                    stop=n_frames,
                    method="heuristic",
                    model_id="",
                    prompt_hash="",
                    reason="synthetic cut",
                )
            )
            for i in range(0, n_frames, 4):
                row = (r["traj_id"], i, names[(k + i) % len(names)], 0.9, [2, 2, 12, 14], "color", "", "")
                for col, v in zip(LANDMARKS.names, row, strict=True):
                    lms[col].append(v)
    write_table(pa.Table.from_pylist(segs, schema=SEGMENTS), segments_path, "segments")
    write_table(pa.table(lms, schema=LANDMARKS), landmarks_path, "landmarks")
    return len(segs)
