"""LCVN-WM: parameter counts, per-frame AdaLN, checkpoints, prediction (the released key map:
test_models_wm_release.py)."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from tolerance import f32

from lcvn_bench.errors import ConfigError
from lcvn_bench.models.wm.ldit import DiTBlock
from lcvn_bench.models.wm.model import PRESETS, LCVNWorldModel, WMConfig

#: docs/models.md (§1.2): trainable parameters in millions, (with language, without).
TABLE = {"S": (36.5, 33.0), "B": (145.2, 131.9), "L": (484.6, 460.9), "XL": (708.7, 678.9)}

TINY = replace(
    PRESETS["tiny"],
    hidden=32,
    depth=2,
    heads=2,
    language_layers=(1,),
    text_encoder="hashing",
    text_dim=16,
    latent_channels=3,
    latent_size=8,
    patch=2,
    context=2,
)


def _count(cfg: WMConfig) -> float:
    with torch.device("meta"):
        m = LCVNWorldModel(cfg)
    return sum(p.numel() for p in m.parameters() if p.requires_grad) / 1e6


@pytest.mark.parametrize("size", ["S", "B", "L", "XL"])
def test_parameter_counts_match_the_table(size: str) -> None:
    with_lang, without = TABLE[size]
    assert round(_count(PRESETS[size]), 1) == with_lang
    assert round(_count(replace(PRESETS[size], use_language=False)), 1) == without


def test_xl_is_the_released_configuration() -> None:
    xl = PRESETS["XL"]
    assert (xl.hidden, xl.depth, xl.heads, xl.patch, xl.context) == (1152, 28, 16, 2, 4)
    assert xl.language_layers == (7, 14, 21)
    assert (xl.latent_channels, xl.latent_size, xl.text_dim) == (4, 32, 512)
    assert _count(xl) == pytest.approx(708.7, abs=0.05)


def _randomise(m: torch.nn.Module, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in m.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.2)


def _token_wise_block(block: DiTBlock, x: torch.Tensor, c: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
    """The release's LDiTBlock written out with its token-wise AdaLN: c repeated over each frame's
    P tokens, every modulation computed per token (DFoT ``dit3d.py`` / LCVN ``ldit.py``)."""
    ct = c.repeat_interleave(x.shape[1] // c.shape[1], dim=1)  # (B, N, D)

    def ada(norm: torch.nn.Module, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        shift, scale, gate = norm.modulation(ct).chunk(3, dim=-1)
        return norm.norm(x) * (1 + scale) + shift, gate

    released = block.residual == "released"
    h, g = ada(block.norm1, x)
    x = (h if released else x) + g * block.attn(h, None)
    h, g = ada(block.norm_ca, x)
    x = x + g * block.ca(h, text)
    h, g = ada(block.norm2, x)
    return (h if released else x) + g * block.mlp(h)


@pytest.mark.parametrize("residual", ["released", "standard"])
def test_per_frame_adaln_equals_token_wise(residual: str) -> None:
    torch.manual_seed(0)
    block = DiTBlock(32, 4, 4.0, cross_attention=True, residual=residual)  # type: ignore[arg-type]
    _randomise(block)
    b, t, p = 2, 3, 5
    x = torch.randn(b, t * p, 32)
    c = torch.randn(b, t, 32)
    text = torch.randn(b, 1, 32)
    per_frame = block(x, c, None, text)
    token_wise = _token_wise_block(block, x, c, text)  # the release's form
    # The forms differ only in the rows the modulation layer's GEMM sees (t vs t * p), so its kernel
    # may sum each 32-term dot product in another order: a few float32 roundings (eps = 1.2e-7) of
    # the output scale, carried through the block's 4 linear layers. 16 eps of max|out| bounds that
    # (measured: up to 2.5 eps with AVX2 kernels, 0 with ATEN_CPU_CAPABILITY=default).
    assert torch.allclose(per_frame, token_wise, rtol=0, atol=f32(float(per_frame.abs().max()), 16))
    assert not torch.allclose(per_frame, x)


def test_checkpoint_round_trip_gives_identical_predictions(tmp_path: Path) -> None:
    from lcvn_bench.models.checkpoint import load_model

    torch.manual_seed(0)
    model = LCVNWorldModel(TINY)
    _randomise(model)
    model.eval()
    model.save_pretrained(tmp_path / "m")
    saved = json.loads((tmp_path / "m" / "config.json").read_text())
    assert saved["hidden"] == TINY.hidden and saved["language_layers"] == list(TINY.language_layers)
    from safetensors.torch import load_file

    keys = set(load_file(str(tmp_path / "m" / "model.safetensors")))
    assert keys == set(model.state_dict())  # every parameter saved, action encoder and text projection too
    assert any(k.startswith("action_encoder.") for k in keys) and any(
        k.startswith("text_projection.") for k in keys
    )
    back = load_model(LCVNWorldModel, tmp_path / "m").eval()
    ctx = torch.randn(3, 2, 3, 8, 8)
    acts = torch.randn(3, 3, 4)
    texts = ["turn left", "", "go to the door"]
    a = model.sample_next(ctx, acts, texts, steps=4, generator=torch.Generator().manual_seed(1))
    b = back.sample_next(ctx, acts, texts, steps=4, generator=torch.Generator().manual_seed(1))
    assert torch.equal(a, b)
    assert not torch.allclose(a, torch.zeros_like(a))


def test_language_changes_the_prediction_and_empty_text_skips_it() -> None:
    torch.manual_seed(0)
    model = LCVNWorldModel(TINY).eval()
    _randomise(model)
    acts = torch.randn(1, 3, 4)
    x = torch.randn(1, 3, 3, 8, 8)
    k = torch.tensor([[0, 0, 500]])
    t1, m1 = model.embed_text(["turn left at the red stall"])
    t2, m2 = model.embed_text(["go straight past the bench"])
    assert not torch.allclose(model(x, k, acts, t1, m1), model(x, k, acts, t2, m2))
    # Same batch shape with and without text, so the same kernels run and each row's arithmetic is
    # the same: "" must skip cross-attention exactly, on any CPU. (Against a batch of one, a GEMM
    # blocked for 1 row instead of 2 rounds differently: 4e-6 to 6e-6 here, more elsewhere.)
    batch = (x.repeat(2, 1, 1, 1, 1), k.repeat(2, 1), acts.repeat(2, 1, 1))
    none = model(*batch, None, None)
    t3, m3 = model.embed_text(["", "turn left"])
    both = model(*batch, t3, m3)
    assert torch.equal(both[0], none[0])  # "" skips cross-attention
    assert not torch.equal(both[1], none[1])  # a text does not


def test_causal_and_released_alignments() -> None:
    from models_world import trajectory

    from lcvn_bench.models.data import WindowData

    t = trajectory(0, n=6)
    causal = WindowData([t], window=5, alignment="causal").conditions(t, 1)
    lagged = WindowData([t], window=5, alignment="released").conditions(t, 1)
    assert np.allclose(causal[0], 0) and np.allclose(causal[1:, :3], t.actions[1:5])
    assert np.allclose(lagged[:2], 0) and np.allclose(lagged[2:, :3], t.actions[1:4])  # one-step lag
    assert np.allclose(causal[1:, 3], 0.1)


def test_bundled_demo_checkpoint_loads_strictly() -> None:
    from lcvn_bench.models.checkpoint import load_model, resolve_checkpoint
    from lcvn_bench.models.wm import MODEL

    where = resolve_checkpoint("demo", MODEL.demo_checkpoint)
    declared = json.loads((Path(where) / "config.json").read_text())
    model = load_model(LCVNWorldModel, "demo", demo_name=MODEL.demo_checkpoint)  # strict: shapes must match
    assert declared["hidden"] == model.config.hidden and declared["use_language"] is True
    # what the checkpoint's card declares: its preset and its size
    from lcvn_bench.models.wm.model import preset_name

    assert preset_name(model.config) == "tiny"
    card = (Path(where) / "README.md").read_text(encoding="utf-8")
    declared_m = float(re.search(r"\(([\d.]+) M parameters", card).group(1))  # type: ignore[union-attr]
    assert sum(p.numel() for p in model.parameters()) == pytest.approx(declared_m * 1e6, rel=0.01)


@pytest.mark.parametrize("use_time", [True, False])
def test_use_time_false_removes_the_dt_input(use_time: bool) -> None:
    """The w/o-time ablation: with use_time=false the dt channel cannot change the prediction."""
    torch.manual_seed(0)
    model = LCVNWorldModel(replace(TINY, use_time=use_time)).eval()
    _randomise(model)
    x, k = torch.randn(1, 3, 3, 8, 8), torch.tensor([[0, 0, 500]])
    acts = torch.randn(1, 3, 4)
    other = acts.clone()
    other[..., 3] += 0.5
    same = torch.allclose(model(x, k, acts), model(x, k, other))
    assert same is (not use_time)


def test_preset_name_sees_through_the_variant_options() -> None:
    from lcvn_bench.models.wm.model import preset_config, preset_name

    assert preset_name(preset_config("tiny", {"context": "4", "use_language": "false"})) == "tiny"
    assert preset_name(preset_config("tiny", {"use_time": "false", "ddim_steps": "4"})) == "tiny"
    assert preset_name(PRESETS["XL"]) == "XL"
    assert preset_name(preset_config("tiny", {"hidden": "64"})) == "custom"


def test_a_token_wider_than_the_model_is_refused() -> None:
    """The first tiny preset's defect as a class: 4 x 4 x 12 = 192 values per token into 96 widths."""
    with pytest.raises(ConfigError, match="192 values, more than hidden=96"):
        replace(PRESETS["tiny"], latent_channels=12, pixel_size=32, pixel_unshuffle=2)
    for name, cfg in PRESETS.items():  # every preset passes
        assert cfg.patch**2 * cfg.latent_channels <= cfg.hidden, name


def _cond(moves: list[list[float]], known: list[bool]) -> torch.Tensor:
    out = torch.zeros(1, len(moves), 4)
    for j, (m, k) in enumerate(zip(moves, known, strict=True)):
        if k:
            out[0, j, :3] = torch.tensor(m)
            out[0, j, 3] = 0.1
    return out


def test_actions_are_standardised_by_the_recorded_statistics() -> None:
    """The encoder sees (a - mean) / std of a known row: an action at the training mean reaches it as
    zeros, and two models with different statistics see different inputs for one action."""
    cfg = replace(TINY, action_mean=(0.3, 0.0, 0.0), action_std=(0.1, 0.05, 0.2))
    torch.manual_seed(0)
    model = LCVNWorldModel(cfg)
    seen: list[torch.Tensor] = []
    model.action_encoder.register_forward_hook(lambda _m, inp, _o: seen.append(inp[0]))
    model.condition(_cond([[0, 0, 0], [0.3, 0.0, 0.0], [0.4, 0.05, -0.2]], [False, True, True]))
    moves = seen[0][0, :, :3]
    assert torch.equal(moves[0], torch.zeros(3))  # unknown: all zero, dt 0 as well
    assert torch.allclose(moves[1], torch.zeros(3))  # the mean action
    assert torch.allclose(moves[2], torch.tensor([1.0, 1.0, -1.0]))  # one sd on each axis
    assert torch.allclose(seen[0][0, :, 3], torch.tensor([0.0, 0.1, 0.1]))


def test_every_frame_is_conditioned_unless_context_actions_is_zero() -> None:
    """context_actions=given (the release's data): a context frame's action changes the prediction
    of that frame; zero: it cannot."""
    for mode, changes in (("given", True), ("zero", False)):
        torch.manual_seed(0)
        model = LCVNWorldModel(replace(TINY, context_actions=mode)).eval()
        _randomise(model)
        x, k = torch.randn(1, 3, 3, 8, 8), torch.tensor([[300, 300, 500]])
        a = _cond([[0, 0, 0], [0.3, 0, 0.1], [0.3, 0, 0]], [False, True, True])
        b = a.clone()
        b[0, 1, 2] = -0.4  # another turn into context frame 1
        assert (not torch.allclose(model(x, k, a), model(x, k, b))) is changes, mode


def test_the_action_embedding_is_as_large_as_the_noise_level_embedding() -> None:
    """The release's 1/sqrt(hidden) on raw metres gave an action embedding ~100x smaller than the
    noise level's (docs/models.md, conditioning probe). With standardised inputs and no division,
    a one-sd change of the action moves the embedding by at least a tenth of the typical distance
    between noise-level embeddings at initialisation; with the division it is much smaller."""
    sizes = {}
    for scale in ("unit", "released"):
        torch.manual_seed(0)
        model = LCVNWorldModel(replace(TINY, hidden=96, heads=4, action_scale=scale))
        a, b = _cond([[0.0, 0, 0]], [True]), _cond([[1.0, 0, 0]], [True])  # one sd apart (std 1)
        d_action = float((model.condition(a) - model.condition(b)).norm())
        emb = model.ldit.noise_level_pos_embedding(torch.tensor([100, 500]))
        d_noise = float((emb[0] - emb[1]).norm())
        sizes[scale] = d_action / d_noise
    assert sizes["unit"] > 0.1
    assert sizes["released"] < sizes["unit"] / 5  # sqrt(96) = 9.8


def test_train_wm_records_the_action_statistics_of_its_split() -> None:
    from lcvn_bench.models.data import Trajectory, WindowData
    from lcvn_bench.models.wm.train import MIN_ACTION_STD, action_statistics

    acts = np.array([[0.2, 0.0, 0.1], [0.4, 0.0, -0.1], [0.3, 0.0, 0.3]], dtype=np.float32)
    traj = Trajectory("t", "demo", torch.zeros(4, 3, 8, 8), acts, {})
    mean, std = action_statistics(WindowData([traj], window=2))
    assert mean == pytest.approx((0.3, 0.0, 0.1), abs=1e-6)
    # dy never varies: its sd is floored, never 0 (a division by it would blow noise up)
    assert std == pytest.approx(
        (float(np.std([0.2, 0.4, 0.3])), MIN_ACTION_STD, float(np.std([0.1, -0.1, 0.3]))), abs=1e-6
    )


def test_top_level_share_draws_the_target_at_pure_noise_and_leaves_other_draws_alone() -> None:
    """top_level_share=1: every window's target at T-1, the context as before; 0 (every preset):
    the levels are the ones drawn before the option existed (no extra random draw)."""
    T, cpu = TINY.timesteps, torch.device("cpu")
    forcing = replace(TINY, noise="diffusion_forcing")  # every frame drawn (the tiny preset: clean context)
    plain, top, half = (LCVNWorldModel(replace(forcing, top_level_share=s)) for s in (0.0, 1.0, 0.5))
    torch.manual_seed(0)
    expected = torch.randint(0, T, (256, 3))
    torch.manual_seed(0)
    assert torch.equal(plain.training_levels(256, 3, cpu), expected)
    torch.manual_seed(0)
    k = top.training_levels(256, 3, cpu)
    assert torch.equal(k[:, -1], torch.full((256,), T - 1))
    assert torch.equal(k[:, :-1], expected[:, :-1])
    k = half.training_levels(4000, 3, cpu)
    assert 0.45 < float((k[:, -1] == T - 1).float().mean()) < 0.55
    with pytest.raises(ConfigError):
        replace(TINY, top_level_share=1.5)


def test_a_top_level_target_beside_clean_context_is_trained() -> None:
    """noise=clean_context: the context (-1) gets no weight, and the target's weight is fused with
    its clean neighbours' as in diffusion forcing, so a target at pure noise (SNR 0) still counts;
    weighed alone it would get 0 and the level that predicts the mean would never be trained."""
    model = LCVNWorldModel(replace(TINY, noise="clean_context"))
    T = TINY.timesteps
    k = model.training_levels(8, 3, torch.device("cpu"))
    assert torch.equal(k[:, :-1], torch.full((8, 2), -1))
    w = model.loss_weights(torch.tensor([[-1, -1, T - 1], [-1, -1, 500]]))
    assert torch.equal(w[:, :-1], torch.zeros(2, 2))
    assert float(w[0, -1]) > 0.5  # fused with two clean neighbours (0.69 with the defaults)
    from lcvn_bench.models.common import diffusion as D

    alone = D.fused_min_snr_weights(model.schedule, torch.tensor([[T - 1]]))
    assert float(alone) == 0.0
