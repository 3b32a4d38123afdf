"""Frame files: PNG checks (signature, size, mode, animation, decompression bombs) and GT resizing."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from lcvn_bench.scoring.protocol import load_protocol

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def check_png(path: Path) -> tuple[str, str] | None:
    """Return (code, message) for a frame file that is not a 256x256 8-bit RGB still PNG, else None.

    Only the header is read here (cheap); pixels are decoded when the frame is scored.
    """
    lim = load_protocol().limits
    w_want, h_want = load_protocol().image_size
    try:
        with open(path, "rb") as f:
            head = f.read(33)
    except OSError as exc:
        return "E_IMAGE_UNREADABLE", f"cannot read ({exc.strerror})"
    if head[:8] != PNG_SIGNATURE:
        return "E_IMAGE_NOT_PNG", "not a PNG file (signature); save frames as PNG"
    if len(head) == 33 and head[12:16] == b"IHDR" and head[25] == 2 and head[24] != 8:
        return "E_IMAGE_MODE", f"{head[24]}-bit RGB, expected 8-bit RGB"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(path, formats=["PNG"]) as im:
                w, h = im.size
                if w * h > int(lim["max_image_pixels"]):
                    return (
                        "E_IMAGE_BOMB",
                        f"declares {w}x{h} pixels (over the {lim['max_image_pixels']} cap); not decoded",
                    )
                if getattr(im, "is_animated", False) or getattr(im, "n_frames", 1) > 1:
                    return "E_IMAGE_ANIMATED", "animated PNG; write one still frame per file"
                if im.mode != "RGB":
                    return "E_IMAGE_MODE", f"mode {im.mode}, expected 8-bit RGB; convert with .convert('RGB')"
                if (w, h) != (w_want, h_want):
                    return "E_IMAGE_SIZE", f"size {w}x{h}, expected {w_want}x{h_want}"
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        return "E_IMAGE_BOMB", "decompression bomb (image too large); refusing to decode"
    except (OSError, SyntaxError, ValueError) as exc:
        return "E_IMAGE_UNREADABLE", f"not a readable PNG ({exc})"
    return None


def load_png_rgb(path: Path) -> NDArray[np.float64]:
    """Decode a checked frame to float64 (256, 256, 3) in [0, 1]. Raises OSError/ValueError if corrupt."""
    with Image.open(path, formats=["PNG"]) as im:
        im.load()
        arr = np.asarray(im.convert("RGB"), dtype=np.uint8)
    return arr.astype(np.float64) / 255.0


def gt_frame_u8(jpeg: bytes) -> NDArray[np.uint8]:
    """A GT frame as the protocol defines it: RGB, bicubic squash to 256x256 (no crop), uint8."""
    size = load_protocol().image_size
    with Image.open(io.BytesIO(jpeg)) as im:
        rgb = im.convert("RGB")
        if rgb.size != size:
            rgb = rgb.resize(size, Image.Resampling.BICUBIC)
        return np.asarray(rgb, dtype=np.uint8)


def gt_frame_rgb(jpeg: bytes) -> NDArray[np.float64]:
    """``gt_frame_u8`` as float64 in [0, 1], the metrics' input."""
    return gt_frame_u8(jpeg).astype(np.float64) / 255.0
