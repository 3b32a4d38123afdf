"""The blind test split (lcvn-v2): both tracks submitted from the public files alone and scored with
the private ground truth; no public file and no error message holds a private value."""

from __future__ import annotations

import hashlib
import io
import json
import re
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from blind_build import write_blind_build
from PIL import Image
from test_scoring_support import write_lines

from lcvn_bench.dataset.blind import imagination_inputs, read_tracks
from lcvn_bench.dataset.export import ExportConfig, export_dataset
from lcvn_bench.dataset.rows import iter_export_rows
from lcvn_bench.dataset.splits import split_stage
from lcvn_bench.dataset.synthetic import write_synthetic_build
from lcvn_bench.errors import ValidationFailed
from lcvn_bench.predictors.runner import run_predictor
from lcvn_bench.records import STYLES
from lcvn_bench.scoring.manifest import load_manifest
from lcvn_bench.scoring.score import score_predictions

K_MAX = 4


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_blind_build(tmp_path_factory.mktemp("blind"))


def _private(build: Path) -> dict[str, Any]:
    return load_manifest(build / "06_private" / "test_manifest.json")


def _u8(jpeg: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(jpeg)) as im:
        return np.asarray(im.convert("RGB").resize((256, 256), Image.Resampling.BICUBIC))


def _public_submission(build: Path, out: Path, n: int = 8) -> Path:
    """Navigation: stand still on the navigation part. Imagination: copy the last public context
    frame for every rollout step of the imagination part. Only files of 06_dataset are read."""
    ds = build / "06_dataset"
    tracks = read_tracks(ds)
    out.mkdir(parents=True, exist_ok=True)
    episodes = []
    for r in iter_export_rows(ds, "test", columns=["id", "instructions"]):
        if tracks[r["id"]] == "navigation":
            for s in STYLES:
                if (r["instructions"] or {}).get(s):
                    episodes.append(
                        {"id": f"{r['id']}#{s}", "actions": [], "stop": True, "imagination": None}
                    )
    for inp in imagination_inputs(ds):
        last = _u8(inp.context_jpeg[-1])
        n_ro = max(0, min(n, inp.n_frames - K_MAX))
        for eid in inp.episode_ids:
            frames = []
            for j in range(n_ro):
                f = f"f/{eid.replace('#', '_')}_{j}.png"
                (out / f).parent.mkdir(exist_ok=True)
                Image.fromarray(last).save(out / f)
                frames.append(f)
            episodes.append(
                {
                    "id": eid,
                    "actions": inp.actions.tolist(),  # public here, and not scored
                    "stop": True,
                    "imagination": {"one_step": None, "rollout": frames or None},
                }
            )
    hdr = {
        "format": "lcvn-bench/predictions",
        "format_version": 1,
        "split": "test",
        "method": {"name": "public-only"},
        "imagination": {"context_frames": K_MAX, "one_step": False, "rollout_steps": n},
    }
    return write_lines(out / "p.jsonl", [hdr, *episodes])


def test_both_tracks_submitted_from_public_files_and_scored_privately(build: Path, tmp_path: Path) -> None:
    m = _private(build)
    tracks = {tid: tr["track"] for tid, tr in m["trajectories"].items()}
    assert set(tracks.values()) == {"navigation", "imagination"}
    s = score_predictions(_public_submission(build, tmp_path / "sub"), m, workers=1)
    n_nav = sum(1 for e in m["episodes"] if tracks[e["trajectory"]] == "navigation")
    n_img = len(m["episodes"]) - n_nav
    assert s["navigation"]["n_episodes"] == n_nav and s["n_episodes_by_track"]["imagination"] == n_img
    assert s["navigation"]["sr"] < 1.0  # standing still does not reach goals
    im = s["imagination"]
    assert im["n_one_step_frames"] == 0 and im["n_rollout_episodes_at"]["8"] > 0
    # the public-only copy-last-frame equals the organisers' run with the private ground truth
    ref = run_predictor(
        "copy-last-frame",
        build / "06_dataset",
        "test",
        tmp_path / "ref" / "c.jsonl",
        manifest=m,
        options={"one_step": "false"},
    )
    r = score_predictions(ref, m, workers=1)["imagination"]
    assert r["summary"]["psnr@8"] == pytest.approx(im["summary"]["psnr@8"], abs=1e-12)
    assert r["rollout_curve"]["ssim"] == pytest.approx(im["rollout_curve"]["ssim"], abs=1e-12)


def _private_values(build: Path) -> tuple[list[bytes], list[float], dict[str, int]]:
    """Frames, pose values and T that only the private folder holds."""
    m = _private(build)
    frames: list[bytes] = []
    poses: list[float] = []
    t_nav: dict[str, int] = {}
    rows = pq.read_table(next((build / "06_private").glob("test-full-*.parquet"))).to_pylist()
    for r in rows:
        track = m["trajectories"][r["id"]]["track"] if r["id"] in m["trajectories"] else "navigation"
        fr = [f["bytes"] for f in r["frames"]]
        first_private = 1 if track == "navigation" else K_MAX
        frames += fr[first_private:]
        if track == "navigation":
            t_nav[r["id"]] = len(fr)
            poses += [v for xy in r["position_m"][1:] for v in xy] + list(r["yaw_rad"][1:])
    # a frame equal to a public one (e.g. a repeated frame) is not private
    public_digests = {
        hashlib.sha256(f["bytes"]).hexdigest()
        for r in iter_export_rows(build / "06_dataset", "test")
        for f in r["frames"]
    }
    frames = [f for f in frames if hashlib.sha256(f).hexdigest() not in public_digests]
    return frames, [v for v in poses if abs(v) > 1e-6], t_nav


def test_no_public_file_holds_a_private_value(build: Path) -> None:
    frames, poses, t_nav = _private_values(build)
    assert frames and poses and t_nav
    public = [p for d in ("06_dataset", "06_lcvn") for p in (build / d).rglob("*") if p.is_file()]
    blobs = {p: p.read_bytes() for p in public}
    private = {hashlib.sha256(f).hexdigest() for f in frames}
    # frames: no public frame (any split of the Parquet data, any LCVN jpg) is a private one, and no
    # other public file embeds one
    for split in ("train", "val_seen", "val_unseen", "test"):
        for r in iter_export_rows(build / "06_dataset", split, columns=["id", "frames"]):
            assert not {hashlib.sha256(f["bytes"]).hexdigest() for f in r["frames"]} & private, r["id"]
    for p, b in blobs.items():
        assert hashlib.sha256(b).hexdigest() not in private, p
        if p.suffix != ".parquet":
            assert not any(f in b for f in frames), p
    needles = []
    for v in poses:
        needles += [struct.pack("<d", v), struct.pack(">d", v), repr(v).encode()]
    for p, b in blobs.items():
        for nd in needles:
            assert nd not in b, f"a private pose value lies in {p}"
    # T of the navigation part: one frame and no pose per trajectory, nowhere a frame count
    for r in iter_export_rows(build / "06_dataset", "test"):
        if r["id"] in t_nav:
            assert len(r["frames"]) == 1 and r["position_m"] is None and r["delta"] is None
    for tid in t_nav:
        folder = build / "06_lcvn" / "test" / tid
        assert sorted(p.name for p in folder.glob("*.jpg")) == ["0.jpg"]
    report = json.loads((build / "06_dataset" / "export_report.json").read_text())
    assert report["splits"]["test"]["frames"] == sum(
        len(r["frames"]) for r in iter_export_rows(build / "06_dataset", "test", columns=["frames"])
    )


def _messages(build: Path, tmp_path: Path, mutate: Any) -> list[tuple[str, str]]:
    m = _private(build)
    p = _public_submission(build, tmp_path)
    lines = [json.loads(x) for x in p.read_text().splitlines()]
    for ep in lines[1:]:
        mutate(ep, m["trajectories"][ep["id"].split("#")[0]]["track"])
    write_lines(p, lines)
    with pytest.raises(ValidationFailed) as exc:
        score_predictions(p, m, workers=1)
    return [(pr.record or "", pr.message) for pr in exc.value.problems]


def _wrong_everywhere(ep: dict[str, Any], track: str) -> None:
    if track == "navigation":
        ep["imagination"] = {"one_step": [{"t": 1, "frame": "x.png"}], "rollout": ["x.png"] * 30}
        ep["actions"] = [[0.1, 0.0, 0.0]] * 300
    else:
        ep["imagination"]["rollout"] = ["x.png"] * 31
        ep["imagination"]["one_step"] = [{"t": 2, "frame": "y.png"}]


@pytest.mark.parametrize("mutate", [_wrong_everywhere], ids=["wrong-everywhere"])
def test_no_error_message_reveals_private_ground_truth(build: Path, tmp_path: Path, mutate: Any) -> None:
    _, poses, t_nav = _private_values(build)
    msgs = _messages(build, tmp_path, mutate)
    assert len(msgs) > 5
    for rec, msg in msgs:
        tid = rec.split("#")[0]
        if tid in t_nav:
            assert "T =" not in msg and "T=" not in msg, msg
            numbers = {int(x) for x in re.findall(r"\b\d+\b", msg)}
            assert not numbers & {t_nav[tid], t_nav[tid] - 1}, msg
        for v in poses:
            assert repr(v) not in msg and f"{v:.4f}" not in msg


def test_a_build_without_tracks_file_is_all_navigation(tmp_path: Path) -> None:
    """Splits made before lcvn-v2 have no tracks file: test is published in the navigation form
    only, and its private manifest says so (no imagination is asked of data nobody can see)."""
    p = write_synthetic_build(tmp_path / "in", frames_per_traj=10)
    split_stage(p["segments"], tmp_path / "05", instructions_path=p["instructions"])
    (tmp_path / "05" / "test_tracks.json").unlink()
    export_dataset(
        p["store"],
        p["segments"],
        p["instructions"],
        tmp_path / "05",
        tmp_path / "06_dataset",
        private_dir=tmp_path / "06_private",
        config=ExportConfig(lcvn_folders=False),
    )
    assert not (tmp_path / "06_dataset" / "test_tracks.json").exists()
    m = _private(tmp_path)
    assert {tr["track"] for tr in m["trajectories"].values()} == {"navigation"}
    assert all(
        len(r["frames"]) == 1 for r in iter_export_rows(tmp_path / "06_dataset", "test", columns=["frames"])
    )
