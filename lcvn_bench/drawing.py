"""Small drawing helpers shared by the pictures (cards, episode plots, compare plots): a scalable
font and round tick spacings. Pillow only (matplotlib is not a dependency)."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np


@lru_cache(maxsize=16)
def font(size: int) -> Any:
    """DejaVu Sans at ``size`` px where installed, else Pillow's own scalable default font (the
    fixed 11-px bitmap font is what made the old pictures' text unreadable when scaled)."""
    from PIL import ImageFont

    for name in ("DejaVuSans.ttf", "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"):
        try:
            return ImageFont.truetype(name, size)
        except OSError:
            continue
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow 10.0: only the bitmap font
        return ImageFont.load_default()


def nice_step(span: float, ticks: int = 5) -> float:
    """A round tick spacing (1, 2 or 5 times a power of ten) giving about ``ticks`` ticks."""
    raw = max(span, 1e-9) / ticks
    base = float(10 ** np.floor(np.log10(raw)))
    return min((m * base for m in (1, 2, 5, 10) if m * base >= raw), default=10 * base)


def text_width(d: Any, text: str, f: Any) -> float:
    """Width in pixels of ``text`` drawn with font ``f`` on ``ImageDraw`` ``d``."""
    return float(d.textlength(text, font=f))
