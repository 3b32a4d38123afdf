"""lcvn-bench compare: two scores.json of one manifest, paired by episode id, against hand sums."""

from __future__ import annotations

import copy
import csv
import json
from pathlib import Path
from typing import Any

import pytest
from PIL import Image
from test_scoring_support import header, make_manifest, noisy_episodes, write_lines

from lcvn_bench.cli.main import main
from lcvn_bench.errors import UsageError
from lcvn_bench.scoring.compare import compare_scores, draw_plot, render_text
from lcvn_bench.scoring.output import write_episodes_csv
from lcvn_bench.scoring.score import score_with_details


def _scores(episodes: list[dict[str, Any]], **over: Any) -> dict[str, Any]:
    s = {
        "protocol": {"name": "lcvn-v2", "sha256": "p" * 64},
        "split": "val_seen",
        "manifest_sha256": "m" * 64,
        "length_policy": "hold",
        "episodes": episodes,
    }
    s.update(over)
    return s


def _ep(i: str, ate: float, success: bool, track: str = "navigation", **kw: Any) -> dict[str, Any]:
    return {"id": i, "track": track, "style": "concise", "ate_m": ate, "rpe_m": 0.0, "rpe_rot_deg": 0.0,
            "fde_m": ate, "success": success, **kw}  # fmt: skip


# A and B by hand. ATE (navigation episodes e1..e3; e4 is of the imagination part, never scored for
# navigation): A 1.0 2.0 0.5, B 0.25 2.5 0.5 -> B - A = -0.75 +0.5 0 -> mean -0.25/3, 1 better,
# 1 worse, 1 same; means A 3.5/3, B 3.25/3. Success A F T T, B T T F -> +1 0 -1: mean 0, 1 / 1 / 1.
# SSIM (every episode that has it): e1 0.5 -> 0.75, e4 0.8 -> 0.6: diffs +0.25 -0.2, mean 0.025.
A = _scores([_ep("e1", 1.0, False, ssim=0.5), _ep("e2", 2.0, True), _ep("e3", 0.5, True),
             _ep("e4", 9.0, False, track="imagination", ssim=0.8)])  # fmt: skip
B = _scores([_ep("e1", 0.25, True, ssim=0.75), _ep("e2", 2.5, True), _ep("e3", 0.5, False),
             _ep("e4", 0.0, True, track="imagination", ssim=0.6)])  # fmt: skip


def test_numbers_are_the_hand_computed_ones() -> None:
    c = compare_scores(A, B, top=2)
    m = {x.metric: x for x in c.metrics}
    ate = m["ate_m"]
    assert ate.n == 3  # e4 (imagination track) is left out of navigation
    assert ate.mean_a == pytest.approx(3.5 / 3) and ate.mean_b == pytest.approx(3.25 / 3)
    assert ate.mean_diff == pytest.approx(-0.25 / 3)
    assert (ate.improved, ate.worsened, ate.same) == (1, 1, 1)
    sr = m["success"]
    assert sr.higher_is_better and sr.mean_diff == pytest.approx(0.0)
    assert (sr.improved, sr.worsened, sr.same) == (1, 1, 1)
    ssim = m["ssim"]
    assert ssim.n == 2 and ssim.mean_diff == pytest.approx(0.025)
    assert (ssim.improved, ssim.worsened) == (1, 1)  # higher SSIM is better, lower ATE is
    assert [(e.id, e.diff, e.better) for e in c.largest] == [("e1", -0.75, True), ("e2", 0.5, False)]
    text = render_text(c)
    assert "ate_m" in text and "-0.0833" in text and "e1" in text.split("largest")[1]


def test_refuses_scores_that_do_not_measure_the_same_thing() -> None:
    for key, value, what in (
        ("split", "val_unseen", "split"),
        ("manifest_sha256", "x" * 64, "manifest"),
        ("protocol", {"name": "lcvn-v1", "sha256": "p" * 64}, "protocol"),
        ("length_policy", "truncate", "length policy"),
    ):
        other = copy.deepcopy(B)
        other[key] = value
        with pytest.raises(UsageError, match=f"not comparable: {what} "):
            compare_scores(A, other)
    with pytest.raises(UsageError, match="different episodes"):
        compare_scores(A, _scores(B["episodes"][:3]))
    with pytest.raises(UsageError, match="no per-episode values"):
        compare_scores(A, _scores(None))
    with pytest.raises(UsageError, match="--metric nope"):
        compare_scores(A, B, metric="nope")


def test_plot_is_drawn_with_one_mark_per_episode() -> None:
    c = compare_scores(A, B)
    img = draw_plot(c)
    assert img.width > 2 * img.height * 0.9  # two square panels side by side
    import numpy as np

    px = np.asarray(img).astype(int)
    green = np.all(np.abs(px - (30, 140, 60)) < 8, axis=2)
    red = np.all(np.abs(px - (200, 40, 40)) < 8, axis=2)
    assert green.any() and red.any()  # one episode better, one worse


def _run(argv: list[str]) -> int:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    return int(exc.value.code or 0)


def test_end_to_end_from_the_scorer(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two real runs through `score`: compare's means are the difference of the scores' own means."""
    m, mpath = make_manifest(tmp_path, n=8)
    for name, seed in (("a", 1), ("b", 2)):
        p = write_lines(tmp_path / f"{name}.jsonl", [header(), *noisy_episodes(m, seed)])
        csv_out = str(tmp_path / f"{name}.csv")
        assert _run(["score", str(p), "--manifest", str(mpath), "--episodes-csv", csv_out]) == 0
    a, b = (json.loads((tmp_path / f"{n}.scores.json").read_text()) for n in "ab")
    assert len(a["episodes"]) == m["n_episodes"]
    capsys.readouterr()
    rc = _run(["compare", str(tmp_path / "a.scores.json"), str(tmp_path / "b.scores.json"),
               "--plot", str(tmp_path / "c.png"), "--json"])  # fmt: skip
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["command"] == "compare" and doc["exit_code"] == 0
    ate = next(x for x in doc["result"]["metrics"] if x["metric"] == "ate_m")
    assert ate["mean_a"] == pytest.approx(a["navigation"]["ate_m"])
    assert ate["mean_diff"] == pytest.approx(b["navigation"]["ate_m"] - a["navigation"]["ate_m"])
    sr = next(x for x in doc["result"]["metrics"] if x["metric"] == "success")
    assert sr["mean_b"] == pytest.approx(b["navigation"]["sr"])
    assert ate["improved"] + ate["worsened"] + ate["same"] == ate["n"] == a["navigation"]["n_episodes"]
    assert Image.open(tmp_path / "c.png").format == "PNG"
    # the same comparison from the episodes CSVs (what a blind split's scores need)
    for n in "ab":
        s = json.loads((tmp_path / f"{n}.scores.json").read_text())
        s["episodes"] = None
        (tmp_path / f"{n}.noeps.json").write_text(json.dumps(s))
    assert _run(["compare", str(tmp_path / "a.noeps.json"), str(tmp_path / "b.noeps.json")]) == 2
    assert "no per-episode values" in capsys.readouterr().err
    csvs = ["--episodes-csv", str(tmp_path / "a.csv"), "--episodes-csv", str(tmp_path / "b.csv")]
    rc = _run(["compare", str(tmp_path / "a.noeps.json"), str(tmp_path / "b.noeps.json"), "--json", *csvs])
    assert rc == 0
    again = json.loads(capsys.readouterr().out)["result"]["metrics"]
    assert next(x for x in again if x["metric"] == "ate_m")["mean_diff"] == pytest.approx(ate["mean_diff"])
    # a file of another split is refused in one line, exit 2
    b["split"] = "val_unseen"
    (tmp_path / "other.json").write_text(json.dumps(b))
    assert _run(["compare", str(tmp_path / "a.scores.json"), str(tmp_path / "other.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) <= 2 and "not comparable: split val_seen vs val_unseen" in err[0]


def test_blind_split_scores_keep_no_per_episode_values(tmp_path: Path) -> None:
    m, _ = make_manifest(tmp_path, n=4)
    m = {**m, "split": "test"}
    p = write_lines(tmp_path / "p.jsonl", [header(split="test"), *noisy_episodes(m, 1)])
    det = score_with_details(p, m)
    assert det.scores["episodes"] is None
    write_episodes_csv(det.rows, tmp_path / "e.csv")  # the maintainers' CSV still has them
    assert len(list(csv.DictReader((tmp_path / "e.csv").open()))) == m["n_episodes"]
