"""predict: a saved world model and a researcher's own Predictor through the CLI, scored end to end."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from test_baselines_data import make_dataset

from lcvn_bench.cli.main import main
from lcvn_bench.models.wm.model import PRESETS, LCVNWorldModel

CFG = replace(
    PRESETS["tiny"],
    hidden=32,
    depth=2,
    heads=2,
    language_layers=(1,),
    text_encoder="hashing",
    text_dim=16,
    latent_channels=3,
    latent_size=8,
    pixel_size=8,
    pixel_unshuffle=1,
    patch=2,
    context=2,
    ddim_steps=2,
)

MY_PREDICTOR = """
from dataclasses import dataclass
import numpy as np
from lcvn_bench.predictors.interface import Prediction, Predictor

class Turner(Predictor):
    name = "my-turner"
    description = "turns left in place a little, then stops"

    @dataclass(frozen=True)
    class Config:
        checkpoint: str = ""
        yaw: float = 0.1

    def predict(self, episode):
        return Prediction(actions=np.array([[0.0, 0.0, self.config.yaw]] * 3))
"""


def _run(args: list[str]) -> int:
    with pytest.raises(SystemExit) as exc:
        main(args)
    return int(exc.value.code or 0)


@pytest.mark.models
def test_predict_writes_scorable_imagination(tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "ds")
    torch.manual_seed(0)
    LCVNWorldModel(CFG).save_pretrained(tmp_path / "model")
    out = tmp_path / "wm.jsonl"
    rc = _run(
        ["predict", "--model", "lcvn-wm", "--checkpoint", str(tmp_path / "model"), "--dataset", str(data),
         "--split", "val_seen", "--out", str(out),
         "--option", "context_frames=2", "--option", "rollout_steps=3"]
    )  # fmt: skip
    assert rc == 0
    lines = out.read_text().splitlines()
    header, episodes = json.loads(lines[0]), [json.loads(x) for x in lines[1:]]
    assert header["imagination"] == {"context_frames": 2, "one_step": True, "rollout_steps": 3}
    assert header["extra"]["run"]["model"]["config"]["hidden"] == 32
    assert len(episodes) == 9  # 3 trajectories x 3 styles
    first = episodes[0]["imagination"]
    assert first["one_step"] and len(first["rollout"]) == 3
    assert (out.parent / first["rollout"][0]).is_file()
    rc = _run(
        ["score", str(out), "--dataset", str(data), "--split", "val_seen", "--out", str(tmp_path / "s.json")]
    )
    assert rc == 0


def test_own_predictor_runs_through_predict(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    data = make_dataset(tmp_path / "ds")
    (tmp_path / "mypkg").mkdir()
    (tmp_path / "mypkg" / "__init__.py").write_text("")
    (tmp_path / "mypkg" / "turner.py").write_text(MY_PREDICTOR)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "t.jsonl"
    args = ["predict", "--model", "mypkg.turner:Turner", "--dataset", str(data), "--split", "val_seen"]
    assert _run([*args, "--out", str(out), "--option", "yaw=0.2"]) == 0
    ep = json.loads(out.read_text().splitlines()[1])
    assert ep["actions"] == [[0.0, 0.0, 0.2]] * 3
    sys.modules.pop("mypkg.turner", None)


def test_unknown_model_is_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = make_dataset(tmp_path / "ds")
    rc = _run(
        ["predict", "--model", "nope", "--dataset", str(data), "--split", "val_seen", "--out", "x.jsonl"]
    )
    err = capsys.readouterr().err
    assert rc != 0 and "unknown model 'nope'" in err and "lcvn-wm" in err and "Traceback" not in err
