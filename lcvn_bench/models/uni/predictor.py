"""The ``lcvn-uni`` predictor: navigation and imagination from one autoregressive model.

Navigation ("predict both", the release's rollout): from the start frame, each step decodes the
action tokens and then the next frame's image tokens in one constrained pass; the imagined frame
becomes the next step's current observation (its codes are fed back directly). The episode ends
on ``Stop``, on an all-zero action (the release's rule; that step is not an action), or after
``max_steps`` (the release's 26).

Imagination, teacher forced (the protocol's queries): the GT action is written into the action
slots and only the image tokens are decoded. One-step query t: prompt frames start, [t-2,] t-1.
Rollout: the model's own codes are fed back, GT actions drive it. Frames are decoded by the VQ and
upsampled to 256 x 256.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lcvn_bench.errors import UsageError
from lcvn_bench.predictors.interface import EpisodeInput, ImaginationSpec, Prediction, Predictor
from lcvn_bench.predictors.registry import register


@register
class UniPredictor(Predictor):
    name = "lcvn-uni"
    description = (
        "LCVN-Uni: one causal transformer over bin, word and VQ tokens that emits the next action "
        "and the next frame per step (constrained decoding, KV cache)."
    )
    imagines = True

    @dataclass(frozen=True)
    class Config:
        checkpoint: str = "demo"  # run folder, model folder, Hub id or demo
        device: str = "cpu"
        language: bool = True  # False: every instruction is fed as "" (an inference-time ablation)
        max_steps: int = 0  # 0: the checkpoint's (the release's 26)
        context_frames: int = 0  # k of the header; 0: the model's
        one_step: bool = True
        rollout_steps: int = 8
        imagination: bool = True  # False: navigation only (faster)
        threads: int = 1  # torch CPU threads (0: torch's default)
        batch: int = 256  # episodes navigated together (left-padded batched decoding)

    def __init__(self, config: Any = None) -> None:
        super().__init__(config)
        self._model: Any = None
        self._nav: dict[str, tuple[np.ndarray, bool]] = {}

    def load(self) -> Any:
        if self._model is None:
            import torch

            from lcvn_bench.models.checkpoint import load_model
            from lcvn_bench.models.uni import MODEL
            from lcvn_bench.models.uni.model import LcvnUni

            if self.config.threads > 0:  # 1 was fastest for the tiny model (and on a loaded machine)
                torch.set_num_threads(self.config.threads)
            model = load_model(LcvnUni, self.config.checkpoint, demo_name=MODEL.demo_checkpoint)
            self._model = model.eval().to(self.config.device)
            k = self.config.context_frames
            if k and k < model.config.context_frames:
                raise UsageError(
                    f"lcvn-uni: the model needs {model.config.context_frames} context frames, "
                    f"the run gives {k}",
                    hint=f"pass --option context_frames={model.config.context_frames}",
                )
        return self._model

    def imagination_spec(self) -> ImaginationSpec | None:
        c = self.config
        if not c.imagination:
            return None
        k = c.context_frames or self.load().config.context_frames
        return ImaginationSpec(context_frames=k, one_step=c.one_step, rollout_steps=c.rollout_steps)

    def method(self) -> dict[str, Any]:
        """The method block names the model's size, k and language use (entries of tiny demo models)."""
        cfg = self.load().config
        blind = not (cfg.use_instruction and self.config.language)
        how = "trained without language" if not cfg.use_instruction else "instructions blanked at inference"
        size = f"tiny ({sum(p.numel() for p in self.load().lm.parameters()) / 1e6:.2f} M)"
        return {
            **super().method(),
            "name": f"lcvn-uni-tiny k={cfg.context_frames}" + (" w/o language" if blind else ""),
            "description": (
                f"LCVN-Uni {size} causal transformer, k={cfg.context_frames}, "
                f"trained on the synthetic training-scale demo data (not the LCVN dataset)"
                + (f"; {how}" if blind else "")
                + ". "
                + self.description
            ),
        }

    def header_extra(self) -> dict[str, Any]:
        return {**super().header_extra(), "model": self.load().describe()}

    # --- one episode --------------------------------------------------------------------------

    def _images(self, start: Any, history: list[Any]) -> list[Any]:
        """The prompt's frames: start, [previous,] current, from the newest of ``history``."""
        k = self._model.config.context_frames
        imgs = [start]
        if k == 2:
            imgs.append(history[-2] if len(history) > 1 else history[-1])
        imgs.append(history[-1])
        return imgs

    def _navigate_all(self, items: list[tuple[str, str, Any]]) -> dict[str, tuple[np.ndarray, bool]]:
        """Navigate every (id, instruction, start codes) at once: one batched step for all live episodes."""
        from lcvn_bench.models.uni.decoding import decode_steps_batched

        model = self._model
        max_steps = self.config.max_steps or model.config.max_steps
        history = {i: [start] for i, _, start in items}
        actions: dict[str, list[list[float]]] = {i: [] for i, _, _ in items}
        stopped: dict[str, bool] = {i: False for i, _, _ in items}
        live = list(items)
        for _ in range(max_steps):
            if not live:
                break
            nxt = []
            for lo in range(0, len(live), max(1, self.config.batch)):
                chunk = live[lo : lo + max(1, self.config.batch)]
                prompts = [
                    model.prompt_ids(text, self._images(start, history[i])) for i, text, start in chunk
                ]
                for (i, text, start), out in zip(
                    chunk, decode_steps_batched(model.lm, prompts, model.grammar), strict=True
                ):
                    action = model.action_of(out)
                    if action is None or not any(action):  # Stop, or the release's all-zero stop
                        stopped[i] = True
                        continue
                    actions[i].append(action)
                    history[i].append(out.codes)
                    nxt.append((i, text, start))
            live = nxt
        return {i: (np.asarray(actions[i], dtype=np.float64).reshape(-1, 3), stopped[i]) for i, _, _ in items}

    def _text(self, episode: EpisodeInput) -> str:
        return episode.instruction if self.config.language else ""

    def prepare(self, episodes: Sequence[EpisodeInput]) -> None:
        """Navigate every episode of the run in batches (the per-episode ``predict`` reuses the result)."""
        model = self.load()
        items = [(e.id, self._text(e), model.vq.encode(e.start_frame_rgb()[None])[0]) for e in episodes]
        self._nav.update(self._navigate_all(items))

    def predict(self, episode: EpisodeInput) -> Prediction:
        import torch

        model = self.load()
        vq = model.vq
        text = self._text(episode)
        start = vq.encode(episode.start_frame_rgb()[None])[0]
        if episode.id not in self._nav:
            self._nav.update(self._navigate_all([(episode.id, text, start)]))
        actions, stopped = self._nav.pop(episode.id)
        one_step = rollout = None
        task = episode.imagination
        if task is not None and task.spec.one_step and task.one_step:
            sets = [self._images(start, list(vq.encode(q.context))) for q in task.one_step]
            codes = model.imagine(text, sets, [q.action for q in task.one_step])
            one_step = dict(zip([q.t for q in task.one_step], vq.decode(codes), strict=True))
        if task is not None and task.rollout is not None:
            history = list(vq.encode(task.rollout.context))
            for a in task.rollout.actions:  # sequential: each step sees the frames imagined before it
                history.append(model.imagine(text, [self._images(start, history)], [a])[0])
            n = len(task.rollout.actions)
            rollout = list(vq.decode(torch.stack(history[-n:])))
        return Prediction(
            actions=actions, stop=stopped, one_step=one_step, rollout=rollout, extra={"steps": len(actions)}
        )
