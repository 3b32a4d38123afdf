"""Golden scores of a seeded synthetic submission (see tests/data/scoring/GOLDEN_NOTE.md).

Regenerate deliberately with LCVN_BENCH_REGEN_GOLDEN=1 and write in the NOTE why they changed.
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
