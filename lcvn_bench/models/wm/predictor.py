"""The ``lcvn-wm`` predictor: imagination (one-step and rollout frames) from a trained world model.

One-step query t: the newest ``context`` GT frames (of the k the protocol gives) and GT action
a_{t-1} -> frame t. Rollout: the model's own latents are fed back (no decode/encode in between),
GT actions a_{k-1}, ... drive it. The WM does not navigate: actions are empty and it stops at
once (its navigation numbers equal stand-still's), like copy-last-frame.

``detail=context`` adds the newest GT context frame's high frequencies (the frame minus its own
codec round trip) to every decoded frame: the tiny preset's 16 px latents cannot carry 256 px
detail. ``detail=none`` is the plain codec decode. The choice is recorded in the header.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from lcvn_bench.errors import UsageError
from lcvn_bench.predictors.interface import EpisodeInput, ImaginationSpec, Prediction, Predictor
from lcvn_bench.predictors.registry import register


@register
class WorldModelPredictor(Predictor):
    name = "lcvn-wm"
    description = (
        "LCVN-WM: language-conditioned diffusion world model (LDiT, diffusion forcing, per-frame DDIM); "
        "imagination only, no navigation."
    )
    imagines = True
    tracks = ("imagination",)

    @dataclass(frozen=True)
    class Config:
        checkpoint: str = "demo"  # run folder, model folder, Hub id or demo
        device: str = "cpu"
        ddim_steps: int = 0  # 0: the checkpoint's
        language: bool = True  # False: every instruction is fed as "" (an inference-time ablation)
        detail: str = "none"  # none | context (see the module doc)
        context_frames: int = 4  # k of the header (the model uses its newest `context` of them)
        one_step: bool = True
        rollout_steps: int = 8
        seed: int = 0
        threads: int = 1  # torch CPU threads (1 is fastest for the tiny presets; 0 = torch's default)

    def __init__(self, config: Any = None) -> None:
        super().__init__(config)
        if self.config.detail not in ("none", "context"):
            raise UsageError(f"lcvn-wm: detail={self.config.detail!r}, expected none or context")
        self._model: Any = None
        self._codec: Any = None
        self._last: dict[tuple[str, str], Prediction] = {}

    def imagination_spec(self) -> ImaginationSpec:
        c = self.config
        return ImaginationSpec(
            context_frames=c.context_frames, one_step=c.one_step, rollout_steps=c.rollout_steps
        )

    def load(self) -> Any:
        if self._model is None:
            import torch

            from lcvn_bench.models.checkpoint import load_model
            from lcvn_bench.models.wm import MODEL
            from lcvn_bench.models.wm.model import LCVNWorldModel
            from lcvn_bench.models.wm.train import make_codec

            if self.config.threads > 0 and self.config.device == "cpu":
                torch.set_num_threads(self.config.threads)
            self._model = load_model(LCVNWorldModel, self.config.checkpoint, demo_name=MODEL.demo_checkpoint)
            self._model.eval().to(self.config.device)
            self._codec = make_codec(self._model.config)
            if self._model.config.context > self.config.context_frames:
                raise UsageError(
                    f"lcvn-wm: the model needs {self._model.config.context} context frames, "
                    f"the run gives {self.config.context_frames}",
                    hint=f"pass --option context_frames={self._model.config.context}",
                )
        return self._model

    def method(self) -> dict[str, Any]:
        """The method block names the preset, k and the ablations, so variants never share a name."""
        from lcvn_bench.models.wm.model import preset_name

        cfg = self.load().config
        without = [
            w
            for w, off in (
                ("language", not (cfg.use_language and self.config.language)),
                ("time", not cfg.use_time),
            )
            if off
        ]
        return {
            **super().method(),
            "name": f"{self.name}-{preset_name(cfg)} k={cfg.context}" + "".join(f" w/o {w}" for w in without),
        }

    def header_extra(self) -> dict[str, Any]:
        model = self.load()
        return {**super().header_extra(), "model": model.describe()}

    def _generator(self, key: str) -> Any:
        """Noise seeded by (seed, trajectory, instruction): equal inputs give equal frames."""
        import torch

        g = torch.Generator(device=self.config.device)
        g.manual_seed(
            int.from_bytes(hashlib.sha256(f"{self.config.seed}/{key}".encode()).digest()[:7], "little")
        )
        return g

    def _cond(self, into: list[np.ndarray | None], dt: float, lag: bool) -> np.ndarray:
        """(len(into), 4) conditions from the action into each frame (None: unknown, an all-zero
        row), the last frame the target; ``lag`` (released alignment) gives frame j the action into
        frame j - 1."""
        rows: list[np.ndarray | None] = [None, *into[:-1]] if lag else list(into)
        out = np.zeros((len(rows), 4), dtype=np.float32)
        for j, a in enumerate(rows):
            if a is not None:
                out[j, :3] = a
                out[j, 3] = dt
        return out

    def _decode(self, latents: Any, detail_from: np.ndarray) -> list[np.ndarray]:
        frames = self._codec.decode(latents)
        if self.config.detail == "context":
            base = self._codec.decode(self._codec.encode(detail_from[None]))[0].astype(np.int16)
            high = detail_from.astype(np.int16) - base
            frames = np.clip(frames.astype(np.int16) + high[None], 0, 255).astype(np.uint8)
        return list(frames)

    def predict(self, episode: EpisodeInput) -> Prediction:
        task = episode.imagination
        if task is None:
            raise UsageError(f"lcvn-wm: episode {episode.id} has no imagination queries")
        model = self.load()
        text = episode.instruction if self.config.language and model.config.use_language else ""
        key = (episode.trajectory_id, text)
        if key not in self._last:  # a trajectory's styles are adjacent; without language they coincide
            self._last = {key: self._imagine(task, text, f"{episode.trajectory_id}/{text}")}
        return self._last[key]

    def _imagine(self, task: Any, text: str, seed_key: str) -> Prediction:
        import torch

        model = self.load()
        cfg = model.config
        k = cfg.context
        steps = self.config.ddim_steps or cfg.ddim_steps
        dev = self.config.device
        gen = self._generator(seed_key)
        lag = cfg.alignment == "released"  # frame j then sees the action into frame j - 1
        one_step = None
        if task.spec.one_step and task.one_step:
            ctx = torch.stack([self._codec.encode(q.context[-k:]) for q in task.one_step]).to(dev)
            # the protocol gives the target's action only: the context rows are unknown
            acts = np.stack([self._cond([*[None] * k, q.action], cfg.dt, lag) for q in task.one_step])
            lat = model.sample_next(
                ctx, torch.from_numpy(acts).to(dev), [text] * len(task.one_step), steps=steps, generator=gen
            )
            frames = [self._decode(lat[i : i + 1], q.context[-1])[0] for i, q in enumerate(task.one_step)]
            one_step = {q.t: f for q, f in zip(task.one_step, frames, strict=True)}
        rollout = None
        if task.rollout is not None:
            ro = task.rollout
            window = self._codec.encode(ro.context[-k:]).to(dev)[None]  # (1, k, C, h, w)
            into: list[np.ndarray | None] = [None] * k  # the GT context's own actions are not given
            outs = []
            for a in ro.actions:
                cond = torch.from_numpy(self._cond([*into, a], cfg.dt, lag))[None].to(dev)
                nxt = model.sample_next(window, cond, [text], steps=steps, generator=gen)
                outs.append(nxt)
                window = torch.cat([window[:, 1:], nxt[:, None]], dim=1)
                into = [*into[1:], a]  # an imagined frame's action is known: the one that made it
            rollout = self._decode(torch.cat(outs), ro.context[-1])
        return Prediction(actions=np.zeros((0, 3)), stop=True, one_step=one_step, rollout=rollout)
