"""The frame invariant: every stored frame is a 3-channel JPEG of exactly its declared size.

A trajectory declares ``width`` x ``height`` for all its frames; the exported dataset inherits them.
By default the check reads each frame's JPEG markers (start and end of image, the SOF header's
size and colour components), cheap enough for every row of an export; ``decode=True`` decodes the
whole frame with Pillow, a decoder independent of the OpenCV path that wrote it (tests,
``check_store``).
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Sequence
from pathlib import Path

from lcvn_bench.errors import StoreError
from lcvn_bench.streams.frames import PNG_MAGIC, jpeg_header


def frame_problem(data: bytes, width: int, height: int, *, decode: bool = False) -> str | None:
    """What is wrong with one frame against its declared size, or None.

    ``decode=False`` (export): the JPEG markers only — start/end of image and the SOF header's size
    and colour components, ~20 us a frame. ``decode=True`` (tests, ``check_store``): Pillow opens and
    decodes the whole frame.
    """
    data = bytes(data)
    if not decode:
        if data[:8] == PNG_MAGIC:
            return "a PNG image, not a JPEG"
        head = jpeg_header(data)
        if head is None or b"\xff\xd9" not in data[-16:]:
            return "not a decodable image (no complete JPEG: start, frame header or end marker missing)"
        w, h, comps = head
        if (w, h) != (width, height):
            return f"{w}x{h} pixels, declared {width}x{height}"
        if comps != 3:
            return f"colour mode {'L' if comps == 1 else f'{comps} components'}, expected RGB (3 channels)"
        return None
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as im:
            if im.format != "JPEG":
                return f"a {im.format} image, not a JPEG"
            if im.size != (width, height):
                return f"{im.size[0]}x{im.size[1]} pixels, declared {width}x{height}"
            if im.mode != "RGB":
                return f"colour mode {im.mode}, expected RGB (3 channels)"
            im.load()
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        return f"not a decodable image ({exc})"
    return None


def check_frames(
    frames: Sequence[bytes], width: int, height: int, *, where: str, decode: bool = False
) -> None:
    """Raise ``StoreError`` naming ``where`` and the first bad frame if any frame breaks the invariant."""
    bad = [(i, p) for i, f in enumerate(frames) if (p := frame_problem(f, width, height, decode=decode))]
    if bad:
        i, why = bad[0]
        raise StoreError(
            f"{where}: frame {i} is {why} ({len(bad)} of {len(frames)} frames do not match)",
            hint="the store was written by an ingest with a frame-size bug: re-ingest it "
            "(`lcvn-bench ingest RAW --out STORE`, after deleting the store's part files)",
        )


def check_store(store_dir: str | Path, *, decode: bool = True) -> int:
    """Check every frame of every trajectory in a trajectory store; returns the number checked."""
    from lcvn_bench.tables import read_table, table_files, table_to_trajectories

    n = 0
    for part in table_files(store_dir):
        for t in table_to_trajectories(read_table(part, "trajectories")):
            check_frames(t.frames_jpeg, t.width, t.height, where=f"{part}: {t.traj_id}", decode=decode)
            n += len(t.frames_jpeg)
    return n


def check_exported_rows(rows: Iterable[dict[str, object]], width: int, height: int, where: str) -> int:
    """Check the ``frames`` of exported dataset rows (dicts with ``frames: [{"bytes": ...}]``)."""
    n = 0
    for r in rows:
        frames = [f["bytes"] for f in r["frames"]]  # type: ignore[attr-defined]
        check_frames(frames, width, height, where=f"{where}: {r['id']}", decode=True)
        n += len(frames)
    return n
