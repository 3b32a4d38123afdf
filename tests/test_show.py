"""lcvn-bench show: a PNG card (frames strip, path, instructions), an HTML card, an HTML index."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from lcvn_bench.dataset.export import export_dataset
from lcvn_bench.dataset.show import _simple_events, card_html, draw_card, find_row, show_command, write_index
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


def _card_data(page):
    import json

    start = page.index("<script type='application/json' id='card-data'>") + len(
        "<script type='application/json' id='card-data'>"
    )
    return json.loads(page[start : page.index("</script>", start)])


def test_html_card_scrubs_every_frame_along_the_path(ds, tmp_path):
    tid = _first(ds, "val_seen")
    show_command(ds / "06_dataset", tid, out=tmp_path / "c.html", index=False, split=None)
    page = (tmp_path / "c.html").read_text()
    row = find_row(ds / "06_dataset", tid)
    data = _card_data(page)
    # one slider position per frame, each frame inline, and the marker's point for each pose
    assert len(data["frames"]) == len(row.traj.frames_jpeg) and data["frames"][0].startswith(
        "data:image/jpeg"
    )
    assert f"max='{len(row.traj.frames_jpeg) - 1}'" in page and "id='scrub'" in page
    assert len(data["pts"]) == len(row.traj.xy_m) and "<svg" in page and "id='pos'" in page
    # the header is text once (no card PNG carrying it a second time), the instructions too
    assert page.count(tid) == 2 and "data:image/png" not in page  # <title> and <h1>
    assert "accepted" in page and "class='private'" not in page and "Private ground truth" not in page


def test_withheld_test_trajectory_is_public_unless_private_is_asked_for(ds, tmp_path):
    tid = _first(ds, "test")
    public = find_row(ds, tid)
    assert not public.traj.has_answers  # the work directory alone: only published data
    msg = show_command(ds, tid, out=tmp_path / "pub.html", index=False, split=None)
    page = (tmp_path / "pub.html").read_text()
    assert "private" not in msg and "Private ground truth" not in page
    assert _card_data(page)["pts"] == [] and "path withheld" in page
    assert len(_card_data(page)["frames"]) == len(public.traj.frames_jpeg)
    # asked for: the private full copy, labelled as such in the HTML card and in the PNG
    msg = show_command(ds, tid, out=tmp_path / "priv.html", index=False, split=None, private=True)
    assert msg.endswith("(private ground truth)")
    private = find_row(ds, tid, private=True)
    assert private.traj.has_answers and len(private.traj.frames_jpeg) > len(public.traj.frames_jpeg)
    page = (tmp_path / "priv.html").read_text()
    assert "class='private'" in page and "Private ground truth" in page
    assert len(_card_data(page)["pts"]) == len(private.traj.xy_m)
    show_command(ds, tid, out=tmp_path / "priv.png", index=False, split=None, private=True)
    show_command(ds, tid, out=tmp_path / "pub.png", index=False, split=None)
    priv_px = np.asarray(Image.open(tmp_path / "priv.png").convert("RGB"))
    pub_px = np.asarray(Image.open(tmp_path / "pub.png").convert("RGB"))
    band = priv_px[2:20, 400:1000]  # the red band across the top, behind its white text
    assert (np.abs(band.astype(int) - (200, 40, 40)).sum(axis=2) < 30).mean() > 0.5
    assert not (np.abs(pub_px[2:20, 400:1000].astype(int) - (200, 40, 40)).sum(axis=2) < 30).any()
    # --private needs the build's private copy; the exported dataset alone has none
    with pytest.raises(UsageError, match="no 06_private"):
        find_row(ds / "06_dataset", tid, private=True)
    with pytest.raises(UsageError, match="public data only"):
        show_command(ds, None, out=tmp_path / "i", index=True, split=None, private=True)


def test_card_escapes_hostile_text(ds):
    from dataclasses import replace

    row = find_row(ds / "06_dataset", _first(ds, "train"))
    evil = "</script><img src=x onerror=alert(1)>"
    traj = replace(row.traj, recording_id=evil, instructions={"concise": evil})
    page = card_html(replace(row, traj=traj, qa_flags={"concise": [evil]}))
    assert evil not in page and "&lt;/script&gt;" in page
    assert page.count("</script>") == 2  # the data block and the script: nothing closed early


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
        card = (tmp_path / "idx" / "cards" / r[10]).read_text()  # each row links to its card
        assert r[0] in card and "id='scrub'" in card
    assert 'ln.href="cards/"+encodeURIComponent(r.card)' in page
    # a long recording path wraps inside its column instead of running under the instructions
    assert ".meta{" in page and "overflow-wrap:anywhere" in page.split(".meta{")[1].split("}")[0]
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


def test_cli_private_flag_and_json(ds, tmp_path, capsys):
    import json

    from lcvn_bench.cli.main import main

    tid = _first(ds, "test")
    for extra, want in (([], False), (["--private"], True)):
        out = tmp_path / f"c{len(extra)}.html"
        with pytest.raises(SystemExit) as exc:
            main(["show", str(ds), tid, "--out", str(out), "--json", *extra])
        assert exc.value.code in (0, None)
        doc = json.loads(capsys.readouterr().out)
        assert doc["result"] == {"card": str(out), "private": want}
        assert ("Private ground truth" in out.read_text()) is want
