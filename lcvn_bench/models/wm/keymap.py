"""The key map between ``LCVNWorldModel`` and the release's LightningModule state dict.

The release (``algorithms/ldit/ldit_video_social.py``) nests the backbone as
``diffusion_model.model`` (DFoT's ``DiT3D``, with the blocks in ``dit_base``) and keeps the action
encoder (``mlp_encoder``) and text projection (``clip_projection``) at the top. Below the prefixes
the names are the same, so the map is a prefix table.

The release's checkpoints are written through its save filter (``_should_include_in_checkpoint`` in
``algorithms/ldit/ldit_video.py``), which keeps only ``diffusion_model.model.*``: the action encoder
(``mlp_encoder.*``) and the text projection (``clip_projection.*``) are never saved, and its own
loader keeps them at their fresh initialisation (models.md §0 item 7). ``load_released`` loads such a
checkpoint the same way and says so in one line (``ReleasedLoad.line``): a dropped head is either
absent as a whole (kept at the model's initialisation) or present as a whole (loaded); anything else
missing from, or unknown inside, the backbone is refused by name. ``tests/data/lcvn_release_keys.json``
holds the release's own key names and shapes, the layout the tests load.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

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
#: The heads the release's save filter drops: our prefix -> its released name.
DROPPED_AT_SAVE: dict[str, str] = {
    "action_encoder.": "mlp_encoder.*",
    "text_projection.": "clip_projection.*",
}
#: What the release's checkpoints may hold: under this prefix every key must map to ours; keys
#: outside it (the frozen CLIP tower, the diffusion schedule's buffers) are not weights of ours.
BACKBONE = "diffusion_model.model."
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


@dataclass(frozen=True)
class ReleasedLoad:
    """What ``load_released`` did: the heads kept at initialisation and the released keys not used."""

    initialised: tuple[str, ...]  # released names of the dropped heads absent from the checkpoint
    n_initialised: int  # tensors of ours kept at their initialisation
    n_loaded: int  # tensors of ours loaded from the checkpoint
    ignored: tuple[str, ...]  # released keys outside the backbone (frozen CLIP, schedule buffers)

    @property
    def line(self) -> str:
        """The one-line report."""
        kept = (
            f"; not saved by the release, kept at initialisation: {', '.join(self.initialised)} "
            f"({self.n_initialised} tensors)"
            if self.initialised
            else ""
        )
        ignored = f"; {len(self.ignored)} released keys outside the model ignored" if self.ignored else ""
        return f"released checkpoint: {self.n_loaded} tensors loaded{kept}{ignored}"


def load_released(
    model: torch.nn.Module, state: Mapping[str, object], *, strict: bool = True
) -> ReleasedLoad:
    """Load a released state dict (or a Lightning checkpoint holding one under ``state_dict``).

    The heads the release's save filter drops (``DROPPED_AT_SAVE``) keep the model's own values
    when absent, as the release's loader keeps its fresh initialisation. ``strict`` (the default)
    refuses, naming them, backbone keys missing or unknown and a head present only in part.
    """
    wrapped = state.get("state_dict")
    inner: Mapping[str, object] = wrapped if isinstance(wrapped, Mapping) else state
    tensors = {k: v for k, v in inner.items() if isinstance(v, torch.Tensor)}
    mapped, unknown = from_released(tensors)
    inside = [k for k in unknown if _strip(k).startswith(BACKBONE)]
    ignored = tuple(k for k in unknown if k not in inside)
    result = model.load_state_dict(mapped, strict=False)
    missing = list(result.missing_keys)
    own = model.state_dict()
    initialised, partial = [], []
    for ours, theirs in DROPPED_AT_SAVE.items():
        head = [k for k in own if k.startswith(ours)]
        absent = [k for k in head if k in missing]
        if head and len(absent) == len(head):
            initialised.append(theirs)
        elif absent:
            partial.append(f"{theirs} ({len(absent)} of {len(head)} tensors missing)")
    dropped = {k for k in missing if any(k.startswith(p) for p in DROPPED_AT_SAVE)}
    backbone_missing = [k for k in missing if k not in dropped]
    if strict and (backbone_missing or result.unexpected_keys or inside or partial):
        raise KeyError(
            "released state dict does not match: "
            f"missing [{', '.join(backbone_missing[:5])}], "
            f"unexpected [{', '.join([*result.unexpected_keys[:5], *inside[:5]])}], "
            f"partial heads [{', '.join(partial)}]"
        )
    return ReleasedLoad(
        initialised=tuple(initialised),
        n_initialised=len(dropped),
        n_loaded=len(own) - len(missing),
        ignored=ignored,
    )
