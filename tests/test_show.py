"""lcvn-bench show: a PNG card (frames strip, path, instructions), an HTML card, an HTML index."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from lcvn_bench.dataset.export import export_dataset
from lcvn_bench.dataset.show import _simple_events, draw_card, find_row, show_command, write_index
from lcvn_bench.dataset.splits import split_stage
from lcvn_bench.dataset.synthetic import write_synthetic_build
from lcvn_bench.errors import UsageError
from lcvn_bench.records import SPLITS


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("show")
    p = write_synthetic_build(root / "in", statuses=("accepted", "draft", "rejected"))
    split_stage(p["segments"], root / "05_splits")
    export_dataset(
        p["store"],
        p["segments"],
        p["instructions"],
        root / "05_splits",
        root / "06_dataset",
        private_dir=root / "06_private",
    )
    return root


def _first(ds, split):
    """The first published id of ``split`` (the test split is published under opaque ids)."""
    from lcvn_bench.dataset.rows import iter_export_rows

    return next(iter_export_rows(ds / "06_dataset", split, columns=["id"]))["id"]


def test_png_card(ds, tmp_path):
    tid = _first(ds, "train")
    msg = show_command(ds / "06_dataset", tid, out=tmp_path / "c.png", index=False, split=None)
    assert msg.endswith("c.png")
    img = Image.open(tmp_path / "c.png")
    assert img.format == "PNG" and img.width >= 1100
    px = np.asarray(img.convert("RGB"))
    # the frames strip holds the trajectory's frames: its pixels are not the white background
    strip = px[60:80, 10:170]
    assert (strip != 255).any()
    # start (green) and end (red) markers are drawn on the path
    assert ((px[..., 1] > 140) & (px[..., 0] < 60) & (px[..., 2] < 90)).any()
    assert ((px[..., 0] > 180) & (px[..., 1] < 50) & (px[..., 2] < 50)).any()


def test_html_card_and_withheld_test_uses_private_copy(ds, tmp_path):
    tid = _first(ds, "test")
    show_command(ds / "06_dataset", tid, out=tmp_path / "c.html", index=False, split=None)
    page = (tmp_path / "c.html").read_text()
    assert "data:image/png;base64," in page and tid in page and "accepted" in page
    # through the work directory, the private full copy gives the test trajectory its path
    row = find_row(ds, tid)
    assert row.traj.has_answers and len(row.traj.frames_jpeg) > 1
    assert not find_row(ds / "06_dataset", tid).traj.has_answers


def _index_data(folder):
    import json

    js = (folder / "rows.js").read_text()
    assert js.startswith("window.LCVN_INDEX=") and js.endswith(";\n")
    return json.loads(js[len("window.LCVN_INDEX=") : -2])


def test_index(ds, tmp_path):
    p = write_index(ds / "06_dataset", tmp_path / "idx", "train")
    page = p.read_text()
    assert "rows.js" in page and "data:image" not in page  # no image inline: the page stays light
    data = _index_data(tmp_path / "idx")
    ids = (ds / "05_splits" / "train.txt").read_text().split()
    assert [r[0] for r in data["rows"]] == sorted(ids)
    for r in data["rows"]:
        img = Image.open(tmp_path / "idx" / "img" / r[6])
        assert img.format == "JPEG" and img.size == (380, 48)
        assert r[2] == "train" and len(r[7]) == len(r[8]) == len(r[9]) == 3
    with pytest.raises(UsageError, match="unknown split"):
        show_command(ds / "06_dataset", None, out=tmp_path / "x", index=True, split="dev")


def test_index_reuses_images_and_drops_stale_ones(ds, tmp_path):
    out = tmp_path / "idx"
    write_index(ds / "06_dataset", out)  # all splits
    rows = _index_data(out)["rows"]
    from lcvn_bench.dataset.rows import iter_export_rows

    exported = [(r["id"], s) for s in SPLITS for r in iter_export_rows(ds / "06_dataset", s, columns=["id"])]
    assert [(r[0], r[2]) for r in rows] == exported
    imgs = {p.name: p.stat().st_mtime_ns for p in (out / "img").iterdir()}
    assert sorted(imgs) == sorted(r[6] for r in rows)
    from lcvn_bench.dataset.blind import read_tracks

    # the navigation part of the blind test split is published without poses (the imagination
    # part publishes its context: frames, poses and actions, see docs/protocol.md)
    tracks = read_tracks(ds / "06_dataset")
    withheld = [r for r in rows if r[2] == "test" and tracks.get(r[0], "navigation") == "navigation"]
    assert withheld and all(r[5] is None for r in withheld)
    (out / "img" / rows[0][6]).unlink()
    stale = out / "img" / "gone.0123456789ab.jpg"
    stale.write_bytes(b"x")
    write_index(ds / "06_dataset", out, workers=2)
    after = {p.name: p.stat().st_mtime_ns for p in (out / "img").iterdir()}
    assert sorted(after) == sorted(imgs) and not stale.exists()
    redrawn = [n for n in after if after[n] != imgs.get(n)]
    assert redrawn == [rows[0][6]]  # only the missing image was drawn again
    assert _index_data(out)["rows"] == rows  # same rows with 2 workers as with 1


def test_unknown_id(ds):
    with pytest.raises(UsageError, match="no trajectory 'nope'"):
        find_row(ds / "06_dataset", "nope")


def test_fallback_events_find_turns_and_stops():
    yaw = np.concatenate([np.zeros(10), np.linspace(0, np.pi / 2, 5), np.full(10, np.pi / 2)])
    step = np.where(np.arange(25) < 5, 0.0, 0.25)[:, None] * np.stack([np.cos(yaw), np.sin(yaw)], 1)
    xy = np.cumsum(step, axis=0)
    ev = _simple_events(xy, yaw, 0.25)
    assert ev.turns and ev.turns[0][2].startswith("left")
    assert ev.stops and ev.stops[0][0] == 0


def test_draw_card_returns_image(ds):
    row = find_row(ds / "06_dataset", _first(ds, "val_seen"))
    assert draw_card(row).size[0] >= 1100
