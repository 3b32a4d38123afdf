"""``LCVNAC``: the agent as a trainable, saveable model on top of a frozen world model.

It plugs into the shared training loop (``lcvn_bench.models.training.train``) through
``loss(batch)`` and saves through huggingface_hub's ``PyTorchModelHubMixin`` (safetensors + config
JSON). Only the agent's parameters are saved; the frozen world model and the frozen text encoder are
named in the config (the WM checkpoint it was trained against, the encoder's name) and attached
again at load time (``attach``), so an AC checkpoint always travels with the WM it was trained in.

Schedule (``LUMOS.training_step``): the first ``gt_phase_steps`` steps are the GT phase (next
states from the data, reward cos(a, a_gt), no actor term); the rest the WM phase.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Protocol

import torch
from huggingface_hub import PyTorchModelHubMixin
from torch import Tensor, nn

from lcvn_bench.errors import ConfigError
from lcvn_bench.models.ac.agent import Dynamics, LCVNAgent
from lcvn_bench.models.ac.config import ACConfig


class LatentWorld(Protocol):
    """What the agent needs of a world model (``lcvn_bench.models.ac.world`` adapts LCVN-WM)."""

    context_frames: int

    @property
    def latent_shape(self) -> tuple[int, int, int]: ...

    def encode(self, frames: Any) -> Tensor: ...  # (N, H, W, 3) uint8 -> (N, C, h, w)

    def decode(self, latents: Tensor) -> Any: ...  # (N, C, h, w) -> (N, 256, 256, 3) uint8

    def dynamics(  # bound to a batch's instructions
        self, instructions: list[str], generator: torch.Generator | None = None
    ) -> Dynamics: ...


class TextEmbedder(Protocol):
    dim: int

    def encode(self, texts: Any) -> Tensor: ...


class LCVNAC(nn.Module, PyTorchModelHubMixin, library_name="lcvn-bench", tags=["lcvn-ac", "lcvn"]):
    """``config``: ``ac`` (ACConfig dict), ``text_encoder`` ({name, dim, model}), ``wm`` ({checkpoint,
    ...}: the world model it is trained in), ``use_language`` (False: the instruction is replaced by
    a zero embedding, for the agent and for the WM), ``gt_phase_steps``."""

    def __init__(self, config: dict[str, Any]) -> None:
        super().__init__()
        for key in ("ac", "text_encoder", "wm"):
            if key not in config:
                raise ConfigError(f"LCVN-AC config has no {key!r} entry")
        self.config_dict = dict(config)
        self.ac_config = ACConfig.from_dict(config["ac"])
        self.use_language = bool(config.get("use_language", True))
        self.gt_phase_steps = int(config.get("gt_phase_steps", 0))
        self.agent = LCVNAgent(self.ac_config)
        # median step count of the training trajectories (set by the trainer, saved with the weights):
        # the navigation cap when the config's max_steps is 0
        self.register_buffer("step_cap", torch.zeros((), dtype=torch.long))
        self._world: LatentWorld | None = None
        self._text: TextEmbedder | None = None

    # ------------------------------------------------------------------ frozen parts

    def attach(self, world: LatentWorld, text: TextEmbedder) -> LCVNAC:
        """Attach the frozen WM and text encoder (they are not sub-modules: never saved, never trained)."""
        d = int(torch.tensor(world.latent_shape).prod())
        if d != self.ac_config.latent_dim:
            raise ConfigError(
                f"the world model's latent has {d} values per frame, "
                f"the agent expects {self.ac_config.latent_dim}",
                hint="train the agent against this world model (lcvn-bench train ac --wm RUN)",
            )
        if text.dim != self.ac_config.text_dim:
            raise ConfigError(f"text encoder dim {text.dim} != the agent's {self.ac_config.text_dim}")
        self._world, self._text = world, text
        return self

    @property
    def world(self) -> LatentWorld:
        if self._world is None:
            raise ConfigError("LCVN-AC has no world model attached (LCVNAC.attach)")
        return self._world

    def embed(self, instructions: list[str]) -> Tensor:
        """(B, text_dim) instruction embeddings; zeros without language."""
        if self._text is None:
            raise ConfigError("LCVN-AC has no text encoder attached (LCVNAC.attach)")
        device = next(self.parameters()).device
        if not self.use_language:
            return torch.zeros(len(instructions), self.ac_config.text_dim, device=device)
        return self._text.encode(instructions).to(device)

    def wm_instructions(self, instructions: list[str]) -> list[str]:
        return list(instructions) if self.use_language else [""] * len(instructions)

    # ------------------------------------------------------------------ training

    def loss(self, batch: dict[str, Any]) -> dict[str, Tensor]:
        """``batch``: latents (B, H, C, h, w), actions (B, H, A), instruction (B str) (``ACWindows``)."""
        step = self.agent.tick() if self.training else self.gt_phase_steps
        latents = batch["latents"].flatten(2)
        instructions = list(batch["instruction"])
        text = self.embed(instructions)
        wm_phase = step >= self.gt_phase_steps
        dynamics = self.world.dynamics(self.wm_instructions(instructions)) if wm_phase else None
        out = self.agent.losses(
            latents,
            batch["actions"],
            text,
            dynamics=dynamics,
            starts=batch.get("start"),
            stopped=batch.get("stopped"),
        )
        out["wm_phase"] = torch.tensor(float(wm_phase))
        return out

    # ------------------------------------------------------------------ inference

    def max_steps(self) -> int:
        """The navigation cap: the config's ``max_steps``, or (0) the recorded training median."""
        if self.ac_config.max_steps > 0:
            return self.ac_config.max_steps
        cap = int(self.step_cap)  # type: ignore[arg-type]
        if cap <= 0:
            raise ConfigError(
                "this LCVN-AC checkpoint has max_steps 0 but no recorded training length",
                hint="pass --option max_steps=N to predict",
            )
        return cap

    @torch.no_grad()
    def navigate(
        self,
        start_frames: Any,
        instructions: list[str],
        *,
        deterministic: bool = True,
        max_steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Open-loop navigation from start frames (B, H, W, 3) uint8: actions (B, L, A), steps (B,),
        imagined latents (B, L, C, h, w) (see ``LCVNAgent.navigate``)."""
        world = self.world
        device = next(self.parameters()).device
        s0 = world.encode(start_frames).to(device)
        shape = s0.shape[1:]
        acts, steps, states = self.agent.navigate(
            s0.flatten(1),
            self.embed(instructions),
            world.dynamics(self.wm_instructions(instructions), generator),
            deterministic=deterministic,
            max_steps=max_steps or self.max_steps(),
            generator=generator,
        )
        return acts, steps, states.reshape(states.shape[0], states.shape[1], *shape)


def load_agent(
    ref: str,
    *,
    wm: str = "",
    ddim_steps: int = 0,
    stop_threshold: float = -1.0,
    max_steps: int = 0,
    device: str = "cpu",
) -> tuple[LCVNAC, dict[str, Any]]:
    """An LCVN-AC checkpoint (run folder, model folder, Hub id or ``demo``) with its world model and
    text encoder attached, ready to navigate; and a description for the predictions header.

    ``wm`` overrides the world model the checkpoint names; ``ddim_steps`` > 0 the WM's sampling
    steps; ``stop_threshold`` >= 0 the stop rule's threshold; ``max_steps`` > 0 the step cap."""
    from lcvn_bench.models.ac import MODEL
    from lcvn_bench.models.ac.world import load_world
    from lcvn_bench.models.checkpoint import load_model, resolve_checkpoint
    from lcvn_bench.models.common.text import make_text_encoder

    where = resolve_checkpoint(ref, MODEL.demo_checkpoint)
    model = load_model(LCVNAC, ref, demo_name=MODEL.demo_checkpoint).to(device).eval()
    wm_ref = wm or str(model.config_dict["wm"]["checkpoint"])
    if str(ref) == "demo" and not wm:
        wm_ref = "demo"  # the bundled agent goes with the bundled WM
    steps = ddim_steps if ddim_steps > 0 else model.ac_config.wm_sampling_steps
    world, wm_info = load_world(wm_ref, steps=steps, device=device)
    t = model.config_dict["text_encoder"]
    text = make_text_encoder(str(t["name"]), int(t.get("dim") or 32), str(t.get("model") or ""))
    model.attach(world, text)
    changes: dict[str, Any] = {}
    if stop_threshold >= 0:
        changes["stop_threshold"] = float(stop_threshold)
    if max_steps > 0:
        changes["max_steps"] = int(max_steps)
    if changes:
        model.agent.cfg = model.ac_config = model.ac_config.replace(**changes)
    try:
        cap = model.max_steps()
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc.message}", hint=exc.hint) from None
    trainer = Path(where).parent / "checkpoint" / "trainer.json"  # a run folder: the step it is at
    steps_done = json.loads(trainer.read_text()).get("step") if trainer.is_file() else None
    info = {
        "checkpoint": str(ref),
        "steps_trained": steps_done,
        "resolved": where,
        "wm": wm_info["checkpoint"],
        "ddim_steps": steps,
        "stop_threshold": model.ac_config.stop_threshold,
        "max_steps": cap,
        "use_language": model.use_language,
        "actor_objective": model.ac_config.actor_objective,
        "text_encoder": t,
    }
    return model, info
