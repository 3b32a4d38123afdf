"""The conditioning probe (lcvn_bench.models.probe) on the bundled checkpoints and the default demo
(what ``make demo`` builds): the world model uses its action, as docs/models.md reports."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("torch")

from typer.testing import CliRunner

from lcvn_bench.cli.main import app
from lcvn_bench.models.probe import probe

pytestmark = [pytest.mark.models, pytest.mark.slow]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("probe") / "demo"
    res = CliRunner().invoke(app, ["build-dataset", "--demo", "--out", str(work)])
    assert res.exit_code in (0, 4), res.output  # 4: the demo's two broken recordings
    return work / "06_dataset"


def test_the_bundled_world_model_uses_its_action(dataset: Path) -> None:
    wm = probe(str(dataset), "val_seen", wm="demo", ac="", rollout=0)["wm"]
    assert wm["windows"] >= 50
    # the GT action predicts the next frame better than a stop (0.70x) and than another window's
    # action, and better than copying the last frame; a 0.6 rad turn moves the prediction more than
    # drawing other noise does (650x; the frame-target WM this preset replaced: 0.13x; docs/models.md)
    assert wm["mse_gt_action"] <= 0.8 * wm["mse_zero_action"]
    assert wm["mse_gt_action"] < wm["mse_copy_last"]
    assert wm["response_turn_0.6rad"] > 2 * wm["response_noise_seed"]
    assert wm["mse_gt_action"] < wm["mse_shuffled_action"]


def test_the_probe_sees_a_change_of_instruction_only_where_the_model_reads_it(dataset: Path) -> None:
    out = probe(str(dataset), "val_seen", wm="demo", ac="demo", rollout=0)
    ac = out["ac"]
    assert ac["episodes"] > 0 and 0 <= ac["stop_rate"] <= 1
    # the agent reads its instruction: another trajectory's moves the endpoint
    assert ac["endpoint_shift_instruction_swap_m"] > 0
    # the language ablation at inference scores the paths as the protocol does (hold)
    assert ac["ate_m_own_instruction"] > 0
    assert ac["ate_m_swapped_instruction"] != ac["ate_m_own_instruction"]
    assert ac["steps_abs_error_at_cap"] >= 0 and ac["steps_abs_error"] >= 0
    if "response_other_instruction" in out["wm"]:
        assert out["wm"]["response_other_instruction"] > 0
