"""Golden scores: a seeded synthetic submission pinned from the scorer (see
tests/data/scoring/GOLDEN_NOTE.md), and one episode set whose scores are derived by hand, so the pin
does not only repeat what the code under test computed.

Regenerate the seeded pin deliberately with LCVN_BENCH_REGEN_GOLDEN=1 and write in the NOTE why it
changed; the hand-derived numbers never change with the code.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest
from test_scoring_support import header, make_manifest, noisy_episodes

from lcvn_bench.scoring.predictions import write_predictions
from lcvn_bench.scoring.score import score_predictions

GOLDEN = Path(__file__).parent / "data" / "scoring" / "golden_scores.json"
STABLE = ("protocol", "split", "length_policy", "n_episodes", "mean_step_m", "navigation")


def _stable(s: dict[str, Any]) -> dict[str, Any]:
    return {k: s[k] for k in STABLE}


def _close(a: Any, b: Any, path: str = "$") -> None:
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, float):
        assert b == pytest.approx(a, rel=1e-9, abs=1e-12), path
    else:
        assert a == b, path


def test_seeded_submission_matches_golden_scores(tmp_path: Path) -> None:
    # The golden file is the frozen lcvn-v1 result: v1 stays scorable and gives the same numbers.
    m, _ = make_manifest(tmp_path, n=20, seed=11, protocol="lcvn-v1")
    p = write_predictions(tmp_path / "p.jsonl", header(), noisy_episodes(m, 5))
    got = _stable(score_predictions(p, m))
    if os.environ.get("LCVN_BENCH_REGEN_GOLDEN") == "1":
        GOLDEN.write_text(json.dumps(got, indent=2, sort_keys=True) + "\n")
    _close(json.loads(GOLDEN.read_text()), got)
    # lcvn-v2 changes imagination only: the same submission has the same navigation numbers
    m2, _ = make_manifest(tmp_path, n=20, seed=11)
    assert m2["protocol"]["name"] == "lcvn-v2"
    v2 = score_predictions(p, m2)
    _close(got["navigation"], v2["navigation"])


def test_hand_derived_golden_episode(tmp_path: Path) -> None:
    """A pin independent of the code under test: every number below is worked out by hand.

    Ground truth (world frame): four poses up the y axis from (5, 2), heading +y (yaw pi/2), one
    metre apart. In the start pose's frame (p' = R(-pi/2)(p - p0)) that is (0,0) (1,0) (2,0) (3,0),
    yaw 0, GT actions (1, 0, 0) x 3. One trajectory of its source: s_bar = 3 m / 3 steps = 1 m.

    concise, actions (1,0,0) (1,0,pi/2) (1,0,0). Integration (x += cos(psi) dx - sin(psi) dy, ...,
    psi updated after the step): poses (0,0) (1,0) (2,0) (2,1), yaw 0 0 pi/2 pi/2.
      ATE  = sqrt((0 + 0 + 0 + |(2,1)-(3,0)|^2) / 4) = sqrt(2/4) = 0.70710678
      FDE  = |(2,1) - (3,0)| = sqrt(2) = 1.41421356; SR: 1.414 < 1 is false -> 0
      RPE  : body-frame steps R(psi_i)^T (p_{i+1} - p_i) are (1,0) (1,0) R(pi/2)^T (0,1) = (1,0),
             the same as GT's -> 0 (the turn changes headings, not the steps as the robot sees them)
      RPE rot = sqrt((0 + (pi/2)^2 + 0) / 3) rad = 90 / sqrt(3) deg = 51.96152423
    intricate, one action (1,0,0), then it stops. Policy hold: N = max(1, 3) + 1 = 4 poses, the
    prediction padded with its last pose: (0,0) (1,0) (1,0) (1,0).
      ATE  = sqrt((0 + 0 + 1 + 4) / 4) = sqrt(5/4) = 1.11803399
      FDE  = |(1,0) - (3,0)| = 2; SR 0
      RPE  = sqrt((0 + 1 + 1) / 3) = sqrt(2/3) = 0.81649658 (steps (1,0) (0,0) (0,0) against (1,0) x 3)
      RPE rot = 0
    landmark, the GT actions: every error 0, FDE 0 < 1 -> SR 1.
    Means over the three episodes: ATE (0.70710678 + 1.11803399) / 3 = 0.60838026,
    RPE 0.81649658 / 3 = 0.27216553, RPE rot 51.96152423 / 3 = 17.32050808,
    FDE (1.41421356 + 2) / 3 = 1.13807119, SR 1/3; in step units (s_bar = 1) the same.
    """
    import math

    import numpy as np
    from test_scoring_support import jpeg

    from lcvn_bench.records import STYLES, BenchmarkTrajectory
    from lcvn_bench.scoring.manifest import build_manifest

    rng = np.random.default_rng(0)
    gt = BenchmarkTrajectory(
        id="recon_hand_0000",
        source="recon",
        recording_id="recon/hand",
        split="val_seen",
        xy_m=np.array([[5.0, 2.0], [5.0, 3.0], [5.0, 4.0], [5.0, 5.0]]),
        yaw_rad=np.full(4, math.pi / 2),
        frames_jpeg=[jpeg(rng) for _ in range(4)],
        step_scale_m=0.25,
        instructions={s: f"{s} instruction" for s in STYLES},
        instruction_status={s: "accepted" for s in STYLES},
    )
    m = build_manifest([gt], "val_seen", dataset="hand")
    assert m["mean_step_m"] == {"recon": pytest.approx(1.0)}
    episodes = [
        {
            "id": "recon_hand_0000#concise",
            "actions": [[1, 0, 0], [1, 0, math.pi / 2], [1, 0, 0]],
            "stop": True,
        },
        {"id": "recon_hand_0000#intricate", "actions": [[1, 0, 0]], "stop": True},
        {"id": "recon_hand_0000#landmark", "actions": [[1, 0, 0]] * 3, "stop": True},
    ]
    nav = score_predictions(write_predictions(tmp_path / "p.jsonl", header(), episodes), m)["navigation"]
    hand = {
        "ate_m": 0.60838026,
        "rpe_m": 0.27216553,
        "rpe_rot_deg": 17.32050808,
        "fde_m": 1.13807119,
        "sr": 1 / 3,
        "ate_steps": 0.60838026,
        "fde_steps": 1.13807119,
    }
    for key, want in hand.items():
        assert nav[key] == pytest.approx(want, abs=5e-8), key
    per_style = {
        "concise": {
            "ate_m": 0.70710678,
            "rpe_m": 0.0,
            "rpe_rot_deg": 51.96152423,
            "fde_m": 1.41421356,
            "sr": 0.0,
        },
        "intricate": {"ate_m": 1.11803399, "rpe_m": 0.81649658, "rpe_rot_deg": 0.0, "fde_m": 2.0, "sr": 0.0},
        "landmark": {"ate_m": 0.0, "rpe_m": 0.0, "rpe_rot_deg": 0.0, "fde_m": 0.0, "sr": 1.0},
    }
    for style, want_style in per_style.items():
        for key, want in want_style.items():
            assert nav["by_style"][style][key] == pytest.approx(want, abs=5e-8), (style, key)
