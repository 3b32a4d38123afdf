"""The key map between ``LCVNWorldModel`` and the release's LightningModule state dict.

The release (``algorithms/ldit/ldit_video_social.py``) nests the backbone as
``diffusion_model.model`` (DFoT's ``DiT3D``, with the blocks in ``dit_base``) and keeps the action
encoder (``mlp_encoder``) and text projection (``clip_projection``) at the top. Below the prefixes
the names are the same, so the map is a prefix table. Its checkpoints drop ``mlp_encoder.*`` and
``clip_projection.*`` at save time (models.md §0 item 7); ``from_released`` therefore reports what
is missing instead of loading silently, and ``strict=True`` refuses a partial state dict.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

#: (ours, released) prefixes; the first match wins, longest first.
PREFIXES: tuple[tuple[str, str], ...] = (
    ("ldit.blocks.", "diffusion_model.model.dit_base.blocks."),
    ("ldit.final_layer.", "diffusion_model.model.dit_base.final_layer."),
    ("ldit.patch_embedder.", "diffusion_model.model.patch_embedder."),
    ("ldit.noise_level_pos_embedding.", "diffusion_model.model.noise_level_pos_embedding."),
    ("action_encoder.", "mlp_encoder."),
    ("text_projection.", "clip_projection."),
)
#: Lightning / DDP / torch.compile wrappers seen in the wild, stripped first.
WRAPPERS = ("module.", "_orig_mod.")


def _strip(key: str) -> str:
    changed = True
    while changed:
        changed = False
        for w in WRAPPERS:
            if key.startswith(w):
                key, changed = key[len(w) :], True
    return key.replace("diffusion_model._orig_mod.", "diffusion_model.")


def to_released(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Our state dict under the release's names."""
    out = {}
    for k, v in state.items():
        for ours, theirs in PREFIXES:
            if k.startswith(ours):
                out[theirs + k[len(ours) :]] = v
                break
        else:
            raise KeyError(f"no released name for {k}")
    return out


def from_released(state: Mapping[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], list[str]]:
    """(our state dict, released keys with no counterpart) from a released state dict."""
    out, unknown = {}, []
    for raw_key, v in state.items():
        k = _strip(raw_key)
        for ours, theirs in PREFIXES:
            if k.startswith(theirs):
                out[ours + k[len(theirs) :]] = v
                break
        else:
            unknown.append(raw_key)
    return out, unknown


def load_released(
    model: torch.nn.Module, state: Mapping[str, torch.Tensor], *, strict: bool = True
) -> list[str]:
    """Load a released state dict into ``model``; returns the released keys that were not used.

    ``strict`` (the default) refuses missing or unexpected backbone keys, naming them, so a
    checkpoint saved without the action encoder or text projection fails loudly.
    """
    mapped, unknown = from_released(state)
    result = model.load_state_dict(mapped, strict=False)
    if strict and (result.missing_keys or result.unexpected_keys or unknown):
        missing = ", ".join(result.missing_keys[:5])
        extra = ", ".join([*result.unexpected_keys[:5], *unknown[:5]])
        raise KeyError(f"released state dict does not match: missing [{missing}], unexpected [{extra}]")
    return unknown
