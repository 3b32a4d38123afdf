"""A blind release holds nothing from which a private value of its test split can be derived.

Every public file of an export is decoded (Parquet rows, the Hugging Face ``datasets`` view, the LCVN
folders, the card, the reports, the ``show --index`` page) and searched for the private lengths,
poses, frames, segment ids and start indices of the test split; a release that would leak is refused
by the export; the returned test scores hold no aggregate of the private lengths.
"""

from __future__ import annotations

import hashlib
import io
import itertools
import json
import re
import struct
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image
from test_blind_test import _public_submission

from lcvn_bench.dataset.blind import read_tracks
from lcvn_bench.dataset.export import ExportConfig, export_dataset
from lcvn_bench.dataset.index import write_index
from lcvn_bench.dataset.leakcheck import NEAR_LEVELS, PrivateFacts, check_release, thumbnail
from lcvn_bench.dataset.rows import iter_export_rows
from lcvn_bench.dataset.splits import MIN_GAP_FRAMES, SegmentSpan, blind_gaps, split_stage
from lcvn_bench.dataset.synthetic import write_synthetic_build
from lcvn_bench.errors import StoreError
from lcvn_bench.records import SPLITS
from lcvn_bench.safepickle import safe_load
from lcvn_bench.scoring.manifest import load_manifest
from lcvn_bench.scoring.score import score_predictions
from lcvn_bench.tables import read_table

K_MAX = 4


def _export(root: Path, p: dict[str, Path], splits: Path, **cfg: Any) -> None:
    export_dataset(
        p["store"],
        p["segments"],
        p["instructions"],
        splits,
        root / "06_dataset",
        lcvn_dir=root / "06_lcvn",
        private_dir=root / "06_private",
        config=ExportConfig(**cfg),
        build_info={"split_seed": 0},
    )


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("release")
    p = write_synthetic_build(root / "in", frames_per_traj=24)
    split_stage(p["segments"], root / "05", instructions_path=p["instructions"])
    _export(root, p, root / "05")
    write_index(root / "06_dataset", root / "index", "test")
    return root


def _sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def _private(build: Path) -> dict[str, Any]:
    """What only the private folder holds, per public test id."""
    m = load_manifest(build / "06_private" / "test_manifest.json")
    names = json.loads((build / "06_private" / "test_ids.json").read_text())["ids"]
    segs = {r["segment_id"]: r for r in read_table(build / "in" / "segments.parquet", "segments").to_pylist()}
    out: dict[str, Any] = {"frames": {}, "poses": set(), "T": {}, "segment": names, "start": {}}
    for r in pq.read_table(next((build / "06_private").glob("test-full-*.parquet"))).to_pylist():
        track = m["trajectories"][r["id"]]["track"] if r["id"] in m["trajectories"] else "navigation"
        first_private = K_MAX if track == "imagination" else 1
        for f in r["frames"][first_private:]:
            out["frames"][_sha(f["bytes"])] = (r["recording_id"], r["id"], f["bytes"])
        if track == "navigation":
            out["T"][r["id"]] = len(r["frames"])
            out["poses"] |= {v for xy in r["position_m"] for v in xy} | set(r["yaw_rad"])
        out["start"][r["id"]] = segs[names[r["id"]]]["start"]
    out["poses"] = {v for v in out["poses"] if abs(v) > 1e-6}
    return out


def _public_files(build: Path) -> list[Path]:
    return [
        p for d in ("06_dataset", "06_lcvn", "index") for p in sorted((build / d).rglob("*")) if p.is_file()
    ]


def _numbers(text: str) -> set[float]:
    return {float(x) for x in re.findall(r"(?<![\w.])-?\d+(?:\.\d+)?(?![\w.])", text)}


def test_release_has_no_private_frame_pose_length_or_position(build: Path) -> None:
    priv = _private(build)
    assert priv["frames"] and priv["poses"] and priv["T"]
    # near-equal within a recording, where neighbouring segments lie (flat synthetic frames of two
    # recordings can be near-equal by chance: across recordings, the exact bytes are compared), and
    # between trajectories (an imagination-part context frame is near its own first target by design)
    private_thumbs = defaultdict(list)
    for rec, tid, b in priv["frames"].values():
        private_thumbs[rec].append((tid, thumbnail(b)))
    public = _public_files(build)
    kinds = {p.suffix for p in public}
    assert {".parquet", ".pkl", ".jpg", ".md", ".json", ".html", ".js"} <= kinds

    def frame_is_public(jpeg: bytes, where: str, rec: str, tid: str) -> None:
        assert _sha(jpeg) not in priv["frames"], where
        th = thumbnail(jpeg)
        for other, pt in private_thumbs[rec]:
            assert other == tid or float(np.abs(th - pt).mean()) > NEAR_LEVELS, (where, other)

    # Parquet, every column of every split
    ints_of: dict[str, set[int]] = defaultdict(set)
    for split in SPLITS:
        for r in iter_export_rows(build / "06_dataset", split):
            for i, f in enumerate(r["frames"]):
                frame_is_public(f["bytes"], f"{split}/{r['id']}/{i}", r["recording_id"], r["id"])
            floats = {v for xy in (r["position_m"] or []) for v in xy} | set(r["yaw_rad"] or [])
            floats |= {v for d in (r["delta"] or []) for v in d}
            assert not floats & priv["poses"], r["id"]
            if split == "test":
                assert r["segment_start"] is None
                # no integer of the row (its published frame count included) is its T or T - 1
                ints_of[r["id"]] |= {len(r["frames"]), *(v for v in r.values() if isinstance(v, int))}
    for tid, T in priv["T"].items():
        assert not ints_of[tid] & {T, T - 1}, tid
    # LCVN folders: pickles decoded, every JPEG
    for folder in (build / "06_lcvn").glob("*/*"):
        data = safe_load(folder / "traj_data.pkl")
        for q in folder.glob("*.jpg"):
            frame_is_public(q.read_bytes(), str(q), data["recording_id"], folder.name)
        if folder.parent.name == "test":
            assert data["answers_withheld"] and not {"position", "yaw", "delta", "segment_start"} & set(data)
            assert [q.name for q in folder.glob("*.jpg")] == ["0.jpg"]
    # every byte of every public file: no private frame embedded, no private pose value encoded
    needles = [
        n for v in priv["poses"] for n in (struct.pack("<d", v), struct.pack(">d", v), repr(v).encode())
    ]
    for p in public:
        b = p.read_bytes()
        assert _sha(b) not in priv["frames"], p
        assert not any(f in b for _, _, f in priv["frames"].values()), p
        assert not any(n in b for n in needles), p
    # the text files (card, reports, tracks, index page and its data): no per-trajectory or summed
    # private length (the navigation part's T and sum of T, the whole test split's frame count)
    # (the synthetic segments have a few lengths only: a sum or mean equal to a public length, of
    # the imagination part or another split, says nothing and is not looked for)
    public_lengths = {
        float(len(r["frames"]))
        for split in SPLITS
        for r in iter_export_rows(build / "06_dataset", split, columns=["frames", "position_m"])
        if r["position_m"] is not None
    }
    aggregates = {float(sum(priv["T"].values())), sum(priv["T"].values()) / len(priv["T"])} - public_lengths
    assert aggregates
    for p in public:
        if p.suffix in (".md", ".json", ".html", ".js"):
            assert not _numbers(p.read_text()) & aggregates, p
    rows = json.loads((build / "index" / "rows.js").read_text()[len("window.LCVN_INDEX=") : -2])["rows"]
    assert {r[0] for r in rows} >= set(priv["T"])
    for row in rows:
        if row[0] in priv["T"]:
            T = priv["T"][row[0]]
            assert not _numbers(json.dumps(row)) & {T, T - 1}, row


def test_hf_view_decodes_to_no_private_frame(
    build: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("datasets")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    from lcvn_bench.dataset.hf import load_lcvn

    priv = _private(build)
    private_px = defaultdict(list)  # decoded pixels, per recording
    for rec, tid, b in priv["frames"].values():
        private_px[rec].append((tid, np.asarray(Image.open(io.BytesIO(b)).convert("RGB"), dtype=np.int16)))
    ds = load_lcvn(build / "06_dataset", cache_dir=str(tmp_path / "hf"))
    for r in ds["test"]:
        assert r["segment_start"] is None
        for im in r["frames"]:
            px = np.asarray(im.convert("RGB"), dtype=np.int16)
            for other, q in private_px[r["recording_id"]]:
                assert other == r["id"] or np.abs(px - q).mean() > NEAR_LEVELS, r["id"]
        if r["id"] in priv["T"]:
            assert len(r["frames"]) == 1 and r["position_m"] is None


def test_nothing_orders_or_places_a_test_trajectory(build: Path) -> None:
    priv = _private(build)
    names = priv["segment"]  # public id -> segment id
    ids = [r["id"] for r in iter_export_rows(build / "06_dataset", "test", columns=["id"])]
    assert ids == sorted(ids) == sorted(names)  # rows in the opaque ids' order
    for pub, sid in names.items():
        assert re.fullmatch(r"[a-z_]+_test_[0-9a-f]{16}", pub) and sid not in pub
    texts = [
        p.read_bytes().decode("utf-8", "replace") for p in _public_files(build) if p.suffix != ".parquet"
    ]
    texts += [json.dumps(r["parent_traj_id"]) for r in iter_export_rows(build / "06_dataset", "test")]
    for sid in names.values():
        assert not any(re.search(rf"(?<![\w.-]){re.escape(sid)}(?![\w])", t) for t in texts), sid
    # the public test segments of one parent trajectory are MIN_GAP_FRAMES or more apart
    segs = {r["segment_id"]: r for r in read_table(build / "in" / "segments.parquet", "segments").to_pylist()}
    by_parent: dict[str, list[tuple[int, int]]] = defaultdict(list)
    for sid in names.values():
        by_parent[segs[sid]["traj_id"]].append((segs[sid]["start"], segs[sid]["stop"]))
    gaps = (build / "05" / "test_gaps.txt").read_text().split()
    assert gaps and not set(gaps) & set(names.values())
    for spans in by_parent.values():
        spans.sort()
        for (_, b), (a, _) in itertools.pairwise(spans):
            assert a - b >= MIN_GAP_FRAMES
    assert set(read_tracks(build / "06_dataset")) == set(names)


def test_gap_rule_keeps_every_other_contiguous_segment() -> None:
    spans = [SegmentSpan(f"t_s{k}", "t", 24 * k, 24 * (k + 1)) for k in range(5)]
    spans.append(SegmentSpan("u_s0", "u", 0, 30))  # alone in its parent: published
    assignment = {s.id: "test" for s in spans} | {"v_s0": "train"}
    assert blind_gaps(spans, assignment) == {"t_s1", "t_s3"}
    # segments shorter than the gap: the next published one starts MIN_GAP_FRAMES after the last
    short = [SegmentSpan(f"w_s{k}", "w", 4 * k, 4 * (k + 1)) for k in range(6)]
    gaps = blind_gaps(short, {s.id: "test" for s in short})
    assert gaps == {"w_s1", "w_s2", "w_s4", "w_s5"}


def _without_gaps(tmp_path: Path) -> dict[str, Path]:
    """A build whose split folder is as made before gaps: every test segment listed, neighbours too."""
    p = write_synthetic_build(tmp_path / "in", frames_per_traj=24)
    split_stage(p["segments"], tmp_path / "05", instructions_path=p["instructions"])
    gaps = (tmp_path / "05" / "test_gaps.txt").read_text()
    assert gaps.strip()
    with open(tmp_path / "05" / "test.txt", "a") as f:
        f.write(gaps)
    (tmp_path / "05" / "test_gaps.txt").unlink()
    return p


def test_neighbours_that_would_leak_are_withheld_and_named(tmp_path: Path) -> None:
    p = _without_gaps(tmp_path)
    n_listed = len((tmp_path / "05" / "test.txt").read_text().split())
    _export(tmp_path, p, tmp_path / "05")
    rep = json.loads((tmp_path / "06_dataset" / "export_report.json").read_text())
    withheld = [d for d in rep["dropped"] if d["reason"].startswith("withheld")]
    published = rep["splits"]["test"]["rows"]
    assert withheld and published and published + len(rep["dropped"]) == n_listed
    # named by public id only (the report ships with the release), and the release holds no leak
    assert all(re.fullmatch(r"\w+_test_[0-9a-f]{16}", d["id"]) for d in withheld)
    assert any("withheld" in n for n in rep["notes"])
    # the export ran its leak check over the staged release and wrote it: nothing leaks; the withheld
    # trajectories are neither published nor scored
    public = {r["id"] for r in iter_export_rows(tmp_path / "06_dataset", "test", columns=["id"])}
    scored = {
        e["trajectory"] for e in load_manifest(tmp_path / "06_private" / "test_manifest.json")["episodes"]
    }
    assert len(public) == published and scored and scored <= public
    assert not public & {d["id"] for d in withheld}


def test_a_leak_past_the_selection_is_refused_and_nothing_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import lcvn_bench.dataset.export as export

    p = _without_gaps(tmp_path)
    # the last gate alone
    monkeypatch.setattr(export, "publishable", lambda cands, k_max, elsewhere=(), thumbs=None: {})
    with pytest.raises(
        StoreError, match=r"export refused: the release would publish private test data: .*private frame"
    ):
        _export(tmp_path, p, tmp_path / "05")
    for d in ("06_dataset", "06_lcvn", "06_private"):
        assert not (tmp_path / d).exists(), d
    assert not list(tmp_path.glob(".06_*"))  # no staging folder left behind


def test_near_equal_frames_are_caught_within_a_recording() -> None:
    # a smooth camera-like view (gradients and a box), 160x120 like the demo's small frames
    yy, xx = np.mgrid[0:120, 0:160]
    img = np.stack([xx * 1.5, yy * 2.0, 255 - xx - yy / 2], axis=-1).clip(0, 255).astype(np.uint8)
    img[40:80, 60:100] = (200, 30, 40)

    def jpeg(a: np.ndarray, q: int) -> bytes:
        buf = io.BytesIO()
        Image.fromarray(a).save(buf, format="JPEG", quality=q)
        return buf.getvalue()

    from types import SimpleNamespace

    # a withheld trajectory: start frame public, the rest private
    t = SimpleNamespace(
        id="x_test_0",
        recording_id="rec",
        frames_jpeg=[jpeg(np.zeros_like(img), 90), jpeg(img, 90)],
        xy_m=np.array([[1.5, 2.5], [1.75, 2.5]]),
    )
    facts = PrivateFacts(K_MAX)
    facts.add(t, "x_s0", "navigation")
    # the same view re-encoded at another quality, in a public row of the same recording
    from lcvn_bench.dataset.leakcheck import _Checker

    c = _Checker(facts)
    c.frame("neighbour start frame", jpeg(img, 75), "y_test_1", "rec")
    c.frame("other view", jpeg(255 - img, 75), "y_test_1", "rec")
    c.frame("same bytes elsewhere", t.frames_jpeg[1], "z", "other-rec")
    c.positions("poses", [[1.75, 2.5]], "rec")
    c.text("card", "see x_s0.")
    assert [m.split(" ")[0] for m in c.leaks] == ["neighbour", "same", "poses", "card"], c.leaks
    assert check_release(Path("/nonexistent"), None, PrivateFacts(K_MAX)) == []


def test_test_scores_hold_no_aggregate_of_private_lengths(build: Path, tmp_path: Path) -> None:
    m = load_manifest(build / "06_private" / "test_manifest.json")
    s = score_predictions(_public_submission(build, tmp_path), m, workers=1)

    def keys(o: Any) -> set[str]:
        if isinstance(o, dict):
            return set(o) | {k for v in o.values() for k in keys(v)}
        if isinstance(o, list):
            return {k for v in o for k in keys(v)}
        return set()

    nav = s["navigation"]
    assert "mean_gt_steps" not in keys(s) and nav["by_source"] and nav["by_style"]
    assert nav["mean_pred_steps"] == 0.0  # the public-only submission stands still
