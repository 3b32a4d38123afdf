"""LCVN-WM against the release's own checkpoint layout (tests/data/lcvn_release_keys.json).

The JSON's "how" entry says how it was made: the release's modules (F1y1113/LCVN at e7a5f8c) built
on the meta device, split by its save filter into the keys a released checkpoint holds ("saved")
and the heads the filter drops ("dropped_at_save": mlp_encoder.*, clip_projection.*).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import torch

from lcvn_bench.models.wm.keymap import load_released, to_released
from lcvn_bench.models.wm.model import PRESETS, LCVNWorldModel, WMConfig

RELEASE = json.loads((Path(__file__).parent / "data" / "lcvn_release_keys.json").read_text())
LAYOUTS = RELEASE["layouts"]


def _config(name: str) -> WMConfig:
    """Our config for one of the JSON's layouts (its "config" entry)."""
    c = LAYOUTS[name]["config"]
    if name.startswith("XL"):
        return replace(PRESETS["XL"], use_language=c["use_language"])
    return replace(
        PRESETS["tiny"],
        hidden=c["hidden"],
        depth=c["depth"],
        heads=c["heads"],
        language_layers=tuple(c["language_layers"]),
        use_language=c["use_language"],
        text_encoder="hashing",
        text_dim=c["text_dim"],
        latent_channels=c["latent_channels"],
        latent_size=c["latent_size"],
        pixel_size=c["latent_size"],
        pixel_unshuffle=1,
        patch=c["patch"],
        context=c["frames"] - 1,
    )


def _shapes(state: dict[str, Any]) -> dict[str, list[int]]:
    return {k: list(v.shape) for k, v in state.items()}


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_our_names_and_shapes_are_the_releases(name: str) -> None:
    with torch.device("meta"):
        model = LCVNWorldModel(_config(name))
    lay = LAYOUTS[name]
    assert _shapes(to_released(model.state_dict())) == {**lay["saved"], **lay["dropped_at_save"]}


def _released_checkpoint(name: str, seed: int = 0) -> dict[str, torch.Tensor]:
    """A checkpoint as the release writes it: random values under exactly its saved keys."""
    g = torch.Generator().manual_seed(seed)
    return {k: torch.randn(s, generator=g) for k, s in LAYOUTS[name]["saved"].items()}


def test_a_checkpoint_as_the_release_saves_it_loads_and_says_so() -> None:
    state = _released_checkpoint("tiny")
    torch.manual_seed(1)
    model = LCVNWorldModel(_config("tiny"))
    fresh = {k: v.clone() for k, v in model.state_dict().items()}
    report = load_released(model, state)
    ours = to_released(model.state_dict())
    assert all(torch.equal(ours[k], v) for k, v in state.items())  # every saved tensor landed
    for k in LAYOUTS["tiny"]["dropped_at_save"]:  # the dropped heads keep the model's initialisation
        assert torch.equal(ours[k], to_released(fresh)[k])
    assert report.initialised == ("mlp_encoder.*", "clip_projection.*")
    assert report.n_initialised == len(LAYOUTS["tiny"]["dropped_at_save"])
    assert report.n_loaded == len(state)
    assert "\n" not in report.line
    assert "mlp_encoder.*" in report.line and "clip_projection.*" in report.line


def test_a_lightning_checkpoint_with_wrappers_and_foreign_keys_loads() -> None:
    # What the release's trainer writes: {"state_dict": ...} with torch.compile's _orig_mod, plus
    # keys its loader ignores (the frozen CLIP tower) and non-tensor entries.
    state = {
        k.replace("diffusion_model.", "diffusion_model._orig_mod."): v
        for k, v in _released_checkpoint("tiny").items()
    }
    state["clip_encoder.text_model.embeddings.position_ids"] = torch.zeros(1, 77)
    report = load_released(LCVNWorldModel(_config("tiny")), {"state_dict": state, "epoch": 3})
    assert report.ignored == ("clip_encoder.text_model.embeddings.position_ids",)
    assert "1 released keys outside the model ignored" in report.line


def test_a_full_state_dict_loads_every_head() -> None:
    # our own exports (to_released) keep every parameter: nothing is left at initialisation
    src = LCVNWorldModel(_config("tiny"))
    report = load_released(LCVNWorldModel(_config("tiny")), to_released(src.state_dict()))
    assert report.initialised == () and report.n_initialised == 0
    assert "initialisation" not in report.line


def test_missing_backbone_keys_and_partial_heads_are_refused_by_name() -> None:
    state = _released_checkpoint("tiny")
    lost = "diffusion_model.model.dit_base.blocks.2.attn.qkv.weight"
    del state[lost]
    with pytest.raises(KeyError, match=r"ldit\.blocks\.2\.attn\.qkv\.weight"):
        load_released(LCVNWorldModel(_config("tiny")), state)
    state = _released_checkpoint("tiny")
    state["mlp_encoder.dt_encoder.0.weight"] = torch.zeros(8, 1)  # one tensor of a dropped head
    with pytest.raises(KeyError, match=r"mlp_encoder\.\* \(\d+ of \d+ tensors missing\)"):
        load_released(LCVNWorldModel(_config("tiny")), state)
    state = _released_checkpoint("tiny")
    state["diffusion_model.model.dit_base.blocks.9.attn.qkv.weight"] = torch.zeros(1)  # a deeper model
    with pytest.raises(KeyError, match=r"blocks\.9"):
        load_released(LCVNWorldModel(_config("tiny")), state)


def test_a_checkpoint_of_another_size_is_refused() -> None:
    with pytest.raises(RuntimeError, match="size mismatch"):
        load_released(LCVNWorldModel(_config("tiny")), {
            k: torch.zeros([2 * d for d in s]) for k, s in LAYOUTS["tiny"]["saved"].items()
        })  # fmt: skip
