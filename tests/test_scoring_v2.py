"""lcvn-v2 imagination rules: the @n episode set is the protocol's, stale GT frames are no targets."""

from __future__ import annotations

import io
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from test_scoring_support import header, oracle_episodes, png, synth_trajectories, write_lines

from lcvn_bench.scoring.images import gt_frame_u8
from lcvn_bench.scoring.manifest import (
    build_manifest,
    gt_jpeg_frames,
    load_manifest,
    stale_frames,
    write_manifest,
)
from lcvn_bench.scoring.protocol import load_protocol
from lcvn_bench.scoring.score import score_predictions
from lcvn_bench.scoring.targets import rules_of


def _manifest(tmp: Path, protocol: str = "lcvn-v2", **kw: Any) -> dict[str, Any]:
    trajs = synth_trajectories(kw.pop("n", 6), kw.pop("seed", 3), t_range=kw.pop("t_range", (3, 30)), **kw)
    m = build_manifest(trajs, "val_seen", dataset="synthetic", protocol=protocol)
    return load_manifest(write_manifest(m, tmp / f"{protocol}.manifest.json"))


def _frame(tid: str, gt_index: int) -> np.ndarray:
    """A deterministic 'prediction' of GT frame ``gt_index``: the same array whatever k or n."""
    seed = zlib.crc32(f"{tid}/{gt_index}".encode()) % 251
    yy, xx = np.mgrid[0:256, 0:256]
    return np.stack([(xx + seed) % 256, (yy * 2 + seed) % 256, (xx + yy + 3 * seed) % 256], -1).astype(
        np.uint8
    )


def _submission(d: Path, m: dict[str, Any], k: int, n: int, gt_copy: bool = False) -> Path:
    """Frames for every target the v2 rules require; each frame depends on its GT index only.
    ``gt_copy``: the frame is the previous GT frame (copy-last-frame's one-step answer)."""
    rules = rules_of(load_protocol(m["protocol"]["name"]))
    d.mkdir(parents=True, exist_ok=True)
    eps = []
    for e in oracle_episodes(m):
        tid = e["id"].split("#")[0]
        T = m["trajectories"][tid]["n_frames"]
        gt = [gt_frame_u8(j) for j in gt_jpeg_frames(m, tid)] if gt_copy else []
        safe = e["id"].replace("#", "_")
        one = []
        for t in rules.one_step_required(k, T):
            f = f"{safe}_o{t}.png"
            png(d / f, arr=gt[t - 1] if gt_copy else _frame(tid, t))
            one.append({"t": t, "frame": f})
        ro = []
        for j in range(rules.rollout_length(k, n, T)):
            f = f"{safe}_r{j}.png"
            gi = rules.rollout_gt_index(k, j)
            s = rules.start(k)
            png(d / f, arr=gt[s - 1] if gt_copy else _frame(tid, gi))
            ro.append(f)
        eps.append({**e, "imagination": {"one_step": one, "rollout": ro or None}})
    imag = {"context_frames": k, "one_step": True, "rollout_steps": n}
    return write_lines(d / "p.jsonl", [header(imagination=imag), *eps])


def test_at_8_episode_set_and_values_do_not_depend_on_declared_n_or_k(tmp_path: Path) -> None:
    m = _manifest(tmp_path)
    lens = [m["trajectories"][e["trajectory"]]["n_frames"] for e in m["episodes"]]
    assert min(lens) < 12 <= max(lens)  # some episodes are too short for @8, some are not
    results = {}
    for k, n in ((4, 8), (4, 20), (1, 8), (1, 20)):
        s = score_predictions(_submission(tmp_path / f"k{k}n{n}", m, k, n), m, workers=1)
        results[(k, n)] = s["imagination"]
    ref = results[(4, 8)]
    expected = sum(1 for x in lens if x >= 12)  # T >= k_max + 8, no stale frame in synthetic data
    assert ref["n_rollout_episodes_at"]["8"] == expected
    for (k, n), im in results.items():
        assert im["n_rollout_episodes_at"]["8"] == expected, (k, n)
        assert im["summary"]["ssim@8"] == ref["summary"]["ssim@8"], (k, n)
        assert im["summary"]["psnr@8"] == ref["summary"]["psnr@8"], (k, n)
        assert im["summary"]["psnr"] == ref["summary"]["psnr"], (k, n)  # one-step: same targets too
        assert im["rollout_curve"]["psnr"][:8] == ref["rollout_curve"]["psnr"], (k, n)
        assert im["n_one_step_frames"] == ref["n_one_step_frames"]


def test_under_v1_the_declared_n_changed_the_at_8_set(tmp_path: Path) -> None:
    """The defect v2 fixes, shown on the frozen v1 rules (which stay scorable as they were)."""
    m = _manifest(tmp_path, protocol="lcvn-v1")
    counts = {}
    for n in (8, 20):
        s = score_predictions(_submission(tmp_path / f"n{n}", m, 4, n), m, workers=1)
        counts[n] = s["imagination"]["n_rollout_episodes"]
    assert counts[20] < counts[8]


def _stale_trajs(n: int = 4) -> list[Any]:
    """Trajectories whose camera repeats every third frame (a 3 Hz camera sampled at 4 Hz); one of
    them repeats by re-encoding (different bytes, the same pixels)."""
    trajs = synth_trajectories(n, 5, t_range=(14, 20))
    for i, t in enumerate(trajs):
        fr = list(t.frames_jpeg)
        for j in range(3, len(fr), 3):
            if i == 0:  # same pixels, other bytes: a PNG of the decoded JPEG
                buf = io.BytesIO()
                with Image.open(io.BytesIO(fr[j - 1])) as im:
                    im.convert("RGB").save(buf, format="PNG")
                fr[j] = buf.getvalue()
            else:
                fr[j] = fr[j - 1]
        t.frames_jpeg = fr
    return trajs


def test_stale_frames_are_found_by_bytes_and_by_pixels() -> None:
    trajs = _stale_trajs(2)
    for t in trajs:
        assert stale_frames(list(t.frames_jpeg)) == list(range(3, len(t.frames_jpeg), 3))
    assert stale_frames(synth_trajectories(1, 0)[0].frames_jpeg) == []


def test_copy_last_frame_gains_nothing_from_stale_frames(tmp_path: Path) -> None:
    trajs = _stale_trajs()
    m2 = load_manifest(write_manifest(build_manifest(trajs, "val_seen"), tmp_path / "v2.json"))
    m1 = load_manifest(
        write_manifest(build_manifest(_stale_trajs(), "val_seen", protocol="lcvn-v1"), tmp_path / "v1.json")
    )
    assert all(m2["trajectories"][t.id]["stale_frames"] for t in trajs)
    v2 = score_predictions(_submission(tmp_path / "c2", m2, 4, 8, gt_copy=True), m2, workers=1)["imagination"]
    v1 = score_predictions(_submission(tmp_path / "c1", m1, 4, 8, gt_copy=True), m1, workers=1)["imagination"]
    # v1: the stale targets are exact copies (100 dB) and lift the one-step mean far above the rollout
    assert v1["summary"]["psnr"] > v1["rollout_curve"]["psnr"][0] + 10
    # v2: left out; one-step and the first rollout step measure the same thing (random frames)
    assert v2["n_stale_frames_skipped"] > 0
    one, first = v2["summary"]["psnr"], v2["rollout_curve"]["psnr"][0]
    assert one < 20 and abs(one - first) < 1.0, (one, first)
    assert v2["n_one_step_frames"] + v2["n_stale_frames_skipped"] >= v1["n_one_step_frames"]


def test_stale_target_of_a_rollout_step_is_left_out_of_that_step(tmp_path: Path) -> None:
    trajs = _stale_trajs(3)
    m = load_manifest(write_manifest(build_manifest(trajs, "val_seen"), tmp_path / "v2.json"))
    s = score_predictions(_submission(tmp_path / "s", m, 4, 8), m, workers=1)["imagination"]
    # entry m is GT index 3 + m: stale indices are multiples of 3, so @3 (index 6) is empty of
    # every trajectory, @1 (index 4) holds them all
    assert s["rollout_curve"]["psnr"][2] is None
    assert s["rollout_curve"]["psnr"][0] is not None


@pytest.mark.parametrize("workers", [1, 3])
def test_worker_count_does_not_change_a_value(tmp_path: Path, workers: int) -> None:
    m = _manifest(tmp_path, n=6)
    p = _submission(tmp_path / "w", m, 2, 8)
    ref = score_predictions(p, m, workers=1)
    got = score_predictions(p, m, workers=workers)
    assert got["imagination"] == ref["imagination"]


def test_protocol_file_declares_the_bounds_the_code_applies() -> None:
    from lcvn_bench.scoring.jsonl import MAX_INTEGER_DIGITS
    from lcvn_bench.scoring.validate_common import _Collector
    from lcvn_bench.scoring.validate_header import _check_header

    p = load_protocol("lcvn-v2")
    assert p.limits["max_integer_digits"] == MAX_INTEGER_DIGITS
    assert rules_of(p).fixed_start == p.limits["context_frames_range"][1] == 4
    n_max = p.limits["max_rollout_steps"]
    for n, ok in ((n_max, True), (n_max + 1, False)):
        c = _Collector(10)
        h = header(imagination={"context_frames": 4, "one_step": True, "rollout_steps": n})
        spec = _check_header(h, "val_seen", c, p)
        assert (spec is not None) == ok and (c.total == 0) == ok
