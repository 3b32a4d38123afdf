"""LCVNAC: the checkpoint round trip, the schedule of phases, the language switch."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from torch import Tensor  # noqa: E402

from lcvn_bench.models.ac.config import TINY  # noqa: E402
from lcvn_bench.models.ac.model import LCVNAC  # noqa: E402

SHAPE = (3, 4, 4)


class PixelWorld:
    """A stand-in latent world for tests: 4x4 mean-pooled pixels; the next latent shifts the last."""

    context_frames = 2
    latent_shape = SHAPE

    def __init__(self) -> None:
        self.calls = 0
        self.instructions: list[list[str]] = []

    def encode(self, frames: np.ndarray) -> Tensor:
        x = torch.from_numpy(np.asarray(frames)).float().permute(0, 3, 1, 2) / 127.5 - 1
        return torch.nn.functional.adaptive_avg_pool2d(x, 4)

    def decode(self, latents: Tensor) -> np.ndarray:
        return np.zeros((len(latents), 256, 256, 3), np.uint8)

    def dynamics(self, instructions: list[str], generator=None):
        self.instructions.append(list(instructions))

        def step(history: Tensor, actions: Tensor) -> Tensor:
            self.calls += 1
            return history[:, -1] + 0.1 * actions[:, -1, :1]

        step.context_frames = self.context_frames  # type: ignore[attr-defined]
        return step


class HashText:
    dim = 8

    def encode(self, texts: list[str]) -> Tensor:
        out = torch.zeros(len(texts), self.dim)
        for i, t in enumerate(texts):
            for w in t.split():
                out[i, hash(w) % self.dim] += 1.0
        return out


def _config(**kw) -> dict:
    ac = TINY.with_sizes(latent_dim=int(np.prod(SHAPE)), text_dim=HashText.dim)
    return {"ac": ac.to_dict(), "text_encoder": {"name": "test"}, "wm": {"checkpoint": "none"}, **kw}


def _batch(b: int = 4):
    g = torch.Generator().manual_seed(0)
    actions = torch.rand(b, TINY.horizon, 3, generator=g) * 0.3
    actions[:, -1] = 0
    return {
        "latents": torch.randn(b, TINY.horizon, *SHAPE, generator=g),
        "actions": actions,
        "instruction": ["turn left at the door"] * b,
        "start": torch.arange(b),  # the stop head's inputs and labels, as ACWindows makes them
        "stopped": torch.arange(TINY.horizon).expand(b, -1) == TINY.horizon - 1,
    }


def test_checkpoint_round_trip(tmp_path) -> None:
    torch.manual_seed(0)
    model = LCVNAC(_config(gt_phase_steps=3)).attach(PixelWorld(), HashText())
    model.train()
    model.loss(_batch())  # advance the step counter (a buffer: saved too)
    model.save_pretrained(tmp_path / "ac")
    again = LCVNAC.from_pretrained(tmp_path / "ac").attach(PixelWorld(), HashText())
    for (k, v), (k2, v2) in zip(model.state_dict().items(), again.state_dict().items(), strict=True):
        assert k == k2 and torch.equal(v, v2), k
    assert again.ac_config == model.ac_config and again.gt_phase_steps == 3
    frames = np.random.default_rng(0).integers(0, 255, (2, 32, 32, 3), dtype=np.uint8)
    model.eval(), again.eval()
    a1 = model.navigate(frames, ["go", "stop"], max_steps=5, generator=torch.Generator().manual_seed(1))
    a2 = again.navigate(frames, ["go", "stop"], max_steps=5, generator=torch.Generator().manual_seed(1))
    for x, y in zip(a1, a2, strict=True):
        torch.testing.assert_close(x, y)


def test_gt_phase_then_wm_phase() -> None:
    torch.manual_seed(0)
    world = PixelWorld()
    model = LCVNAC(_config(gt_phase_steps=2)).attach(world, HashText())
    model.train()
    phases = [model.loss(_batch())["wm_phase"].item() for _ in range(4)]
    assert phases == [0.0, 0.0, 1.0, 1.0]
    assert world.calls == 2 * (TINY.horizon - 1)  # the WM is called only in the WM phase


def test_without_language_the_instruction_reaches_neither_agent_nor_wm() -> None:
    torch.manual_seed(0)
    world = PixelWorld()
    model = LCVNAC(_config(use_language=False)).attach(world, HashText())
    assert model.embed(["turn left", "go"]).abs().sum() == 0
    model.train()
    model.loss(_batch())
    assert world.instructions == [[""] * 4]


def test_the_step_cap_is_the_recorded_training_median_and_travels_with_the_weights(tmp_path) -> None:
    """TINY has max_steps 0: the cap is ``step_cap`` (set by the trainer), saved in the safetensors."""
    from lcvn_bench.errors import ConfigError

    assert TINY.max_steps == 0
    config = _config()
    config["ac"]["stop_head"] = False  # the untrained head would stop anywhere: the cap alone ends here
    model = LCVNAC(config).attach(PixelWorld(), HashText()).eval()
    with pytest.raises(ConfigError, match="no recorded training length"):
        model.max_steps()
    model.step_cap.fill_(3)
    model.save_pretrained(tmp_path / "ac")
    again = LCVNAC.from_pretrained(tmp_path / "ac").attach(PixelWorld(), HashText()).eval()
    assert again.max_steps() == 3
    frames = np.random.default_rng(0).integers(0, 255, (2, 32, 32, 3), dtype=np.uint8)
    model.agent.cfg = model.ac_config = model.ac_config.replace(stop_threshold=0.0)  # never stops
    again.agent.cfg = again.ac_config = again.ac_config.replace(stop_threshold=0.0)
    acts, steps, _ = again.navigate(frames, ["go", "stop"], generator=torch.Generator().manual_seed(1))
    assert acts.shape[1] == 3 and steps.tolist() == [3, 3]
    # a preset cap wins over the recorded one
    again.ac_config = again.ac_config.replace(max_steps=2)
    assert again.max_steps() == 2


def test_the_tiny_agent_acts_within_the_range_of_its_world_models_actions() -> None:
    """action_range_sd (tiny: 4): the tanh bounds of [dx, dy, dyaw] are |mean| + 4 sd of the WM's
    training actions, as its config records them; an explicit action_scale replaces them, and
    giving both is refused by name."""
    from types import SimpleNamespace

    from lcvn_bench.errors import UsageError
    from lcvn_bench.models.ac import train as ac_train

    wm_cfg = SimpleNamespace(action_mean=(0.3, -0.001, 0.003), action_std=(0.15, 0.016, 0.12))
    assert ac_train.action_range(wm_cfg, TINY) == pytest.approx((0.9, 0.065, 0.483))
    four = TINY.replace(action_dim=4, action_scale=(1.0, 1.0, 1.0, 0.25))
    assert ac_train.action_range(wm_cfg, four)[3] == 0.25  # dt keeps its scale
    model, _world, config = ac_train.build_model("tiny", {"wm": "demo"}, max_steps=10)
    mean, std = config["wm"]["config"]["action_mean"], config["wm"]["config"]["action_std"]
    bounds = [abs(m) + 4 * s for m, s in zip(mean, std, strict=True)]
    assert config["ac"]["action_scale"] == pytest.approx(bounds, abs=1e-6)
    assert model.agent.actor.scale.tolist() == pytest.approx(bounds, abs=1e-6)
    _m, _w, given = ac_train.build_model("tiny", {"wm": "demo", "action_scale": "1,1,1"}, max_steps=10)
    assert given["ac"]["action_scale"] == [1.0, 1.0, 1.0] and given["ac"]["action_range_sd"] == 0
    with pytest.raises(UsageError, match="action_scale and action_range_sd"):
        both = {"wm": "demo", "action_scale": "1,1,1", "action_range_sd": "2"}
        ac_train.build_model("tiny", both, max_steps=10)
