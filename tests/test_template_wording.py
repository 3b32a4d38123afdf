"""The template drafter's wording: numbers agree with their nouns, and the scene sentence never
says there is nothing to see when the stop names a landmark."""

from __future__ import annotations

import numpy as np

from lcvn_bench.annotate.backends.template import draft_texts
from lcvn_bench.annotate.metadata import compute_metadata


def _context(n: int, landmarks: list[dict]) -> dict:
    xy = np.stack([np.linspace(0.0, 0.3 * (n - 1), n), np.zeros(n)], axis=1)  # straight, 0.3 m steps
    t_ns = (np.arange(n) * 250_000_000).astype(np.int64)  # 4 Hz
    meta = compute_metadata(xy, np.zeros(n), step_scale_m=0.3, t_ns=t_ns)
    return {"styles": ("intricate",), "metadata": meta.to_dict(), "landmarks": landmarks}


def test_one_second_is_singular() -> None:
    text = draft_texts(_context(5, []), "seg-1")["intricate"]  # 5 frames at 4 Hz: one second
    assert "takes about one second." in text and "1 seconds" not in text


def test_a_stop_landmark_seen_once_is_not_nothing_in_view() -> None:
    bench = {"name": "blue bench", "first_frame": 11, "last_frame": 11, "n_frames": 1, "side": "ahead"}
    for key in ("a", "b", "c", "d"):  # every random phrasing
        text = draft_texts(_context(12, [bench]), key)["intricate"]
        assert "bench" in text
        assert "nothing distinctive" not in text and "no distinctive objects" not in text, text
