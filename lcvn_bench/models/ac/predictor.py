"""``lcvn-wm-ac``: open-loop navigation by LCVN-AC inside LCVN-WM, behind the baselines' Predictor.

Per episode (models.md section 2.3, with the paper's history padding): encode the start frame with
the WM's codec, embed the instruction, sample the plan once from the learner (plan proposal), then
alternate actor and WM until the stop rule (every |a| of [dx, dy, dyaw] below ``stop_threshold``)
or ``max_steps``. The written actions are the moves before the stop; ``stop`` is False when the cap
ended the episode. By default the actor's mean action is taken (deterministic, for the board);
``deterministic=false`` samples actions too, and ``num_samples`` > 1 draws that many rollouts,
writes the first as the prediction and all of them under the episode's ``extra.samples``.
Episodes are navigated ``batch_size`` at a time; a batch's randomness (the plan draw, sampled
actions, the WM's DDIM noise) is seeded by (``seed``, its first episode's id), so the same split,
seed and batch size give the same file.

With ``imagined_dir`` the frames the WM imagined along the agent's own path (decoded by the codec,
256x256 PNG) are written to ``<imagined_dir>/<episode>/s<step>.png`` and listed in ``extra``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import UsageError
from lcvn_bench.hashing import sha256_bytes
from lcvn_bench.models.ac.model import load_agent
from lcvn_bench.predictors.interface import EpisodeInput, Prediction, Predictor
from lcvn_bench.progress import track_chunks


def episode_seed(seed: int, episode_id: str) -> int:
    return int(sha256_bytes(f"{seed}:{episode_id}".encode())[:12], 16)


def _start_frame(episode: EpisodeInput) -> np.ndarray:
    """The start frame as the protocol's 256x256 RGB (so a batch of episodes stacks)."""
    from lcvn_bench.predictors.interface import resize_256

    if episode.start_frame_jpeg is None:
        raise UsageError(f"episode {episode.id} has no start frame")
    return resize_256(episode.start_frame_jpeg)


class WorldModelAgentPredictor(Predictor):
    name = "lcvn-wm-ac"
    description = (
        "LCVN-AC (latent actor-critic, LUMOS-derived) navigating open-loop inside the frozen LCVN-WM: "
        "plan sampled once from the learner, actor and WM alternate until the stop rule or the step cap."
    )
    needs_training = False

    @dataclass(frozen=True)
    class Config:
        checkpoint: str = "demo"  # AC run / model folder, Hub id, or demo
        wm_checkpoint: str = ""  # override the WM the agent was trained in ("" = the one it names)
        ddim_steps: int = 0  # DDIM steps per imagined latent (0 = the agent's training value)
        max_steps: int = 0  # step cap (0 = the agent's: its preset's, or its training median)
        stop_threshold: float = -1.0  # the stop rule's threshold (< 0 = the preset's)
        deterministic: bool = True  # mean actions (the plan is still sampled once, seeded)
        num_samples: int = 1
        seed: int = 0
        imagined_dir: str = ""  # write the imagined frames along the path here ("" = not written)
        batch_size: int = 32  # episodes navigated together
        device: str = "cpu"

    def __init__(self, config: Any = None) -> None:
        super().__init__(config)
        if self.config.num_samples < 1:
            raise UsageError(f"num_samples must be at least 1 (got {self.config.num_samples})")
        self.model: Any = None
        self.info: dict[str, Any] = {}
        self.results: dict[str, list[tuple[np.ndarray, bool, Any]]] = {}

    def load(self) -> Any:
        if self.model is None:
            self.model, self.info = load_agent(
                self.config.checkpoint,
                wm=self.config.wm_checkpoint,
                ddim_steps=self.config.ddim_steps,
                stop_threshold=self.config.stop_threshold,
                max_steps=self.config.max_steps,
                device=self.config.device,
            )
        return self.model

    def prepare(self, episodes: Sequence[EpisodeInput]) -> None:
        """Navigate every episode now, ``batch_size`` at a time (in the given order)."""
        bs = max(1, self.config.batch_size)
        todo = [e for e in episodes if e.id not in self.results]
        for chunk in track_chunks(todo, bs, label="lcvn-wm-ac navigating", unit="episode"):
            self._navigate(chunk)  # progress counts episodes, not batches

    def _navigate(self, batch: Sequence[EpisodeInput]) -> None:
        import torch

        model = self.load()
        frames = np.stack([_start_frame(e) for e in batch])
        instructions = [e.instruction for e in batch]
        cap = model.max_steps()
        runs = []
        for sample in range(self.config.num_samples):
            # the batch's noise (plan, actions, WM) is seeded by (seed, its first episode, sample)
            gen = torch.Generator(device=self.config.device).manual_seed(
                episode_seed(self.config.seed, f"{batch[0].id}#{sample}")
            )
            deterministic = self.config.deterministic and self.config.num_samples == 1
            acts, steps, latents = model.navigate(
                frames, instructions, deterministic=deterministic, max_steps=cap, generator=gen
            )
            runs.append((acts, steps, latents))
        for i, ep in enumerate(batch):
            out = []
            for acts, steps, latents in runs:
                n = int(steps[i])
                out.append((acts[i, :n, :3].double().cpu().numpy(), n < cap, latents[i, :n]))
            self.results[ep.id] = out

    def predict(self, episode: EpisodeInput) -> Prediction:
        if episode.id not in self.results:
            self._navigate([episode])
        runs = self.results.pop(episode.id)
        actions, stopped, latents = runs[0]
        extra: dict[str, Any] = {}
        if self.config.num_samples > 1:
            extra["samples"] = [{"actions": a.tolist(), "stop": s} for a, s, _ in runs]
        if self.config.imagined_dir and len(latents):
            extra["imagined"] = self._write_imagined(episode, latents)
        return Prediction(actions=actions, stop=stopped, extra=extra)

    def _write_imagined(self, episode: EpisodeInput, latents: Any) -> list[str]:
        from PIL import Image

        from lcvn_bench.predictors.runner import episode_dir_name

        folder = Path(self.config.imagined_dir) / episode_dir_name(episode.id)
        folder.mkdir(parents=True, exist_ok=True)
        frames = self.load().world.decode(latents)
        out = []
        for i, f in enumerate(frames, start=1):
            path = folder / f"s{i:03d}.png"
            Image.fromarray(np.asarray(f), mode="RGB").save(path, compress_level=1)
            out.append(str(path))
        return out

    def method(self) -> dict[str, Any]:
        """The entry's method block: the preset, k, the ablation (no instruction / no time) and the
        training budget, so the variants of one board never share a name."""
        m = super().method()
        m["paper"] = "arXiv 2603.26741"
        model = self.load()
        wm_cfg = model.world.wm.config
        trained = model.config_dict.get("trained") or {}
        ablated = (("language", not model.use_language), ("time", not wm_cfg.use_time))
        without = [w for w, off in ablated if off]
        preset = trained.get("preset") or "custom"
        # an agent trained in its GT phase only never learned inside the WM: behaviour cloning
        bc_only = bool(trained) and model.gt_phase_steps >= int(trained.get("max_steps") or 0)
        m["name"] = (
            f"{self.name}-{preset} k={wm_cfg.context}"
            + "".join(f" w/o {w}" for w in without)
            + (" BC only" if bc_only else "")
        )
        if trained:
            data = "/".join(Path(str(trained.get("dataset"))).parts[-2:])
            m["description"] = (
                f"{m['description']} Tiny models on synthetic demo data, not the LCVN dataset: "
                f"LCVN-AC preset {preset}, {self.info.get('steps_trained') or trained.get('max_steps')} "
                f"steps (of {trained.get('max_steps')} planned) on {data} "
                f"{trained.get('split')}, step cap {self.info.get('max_steps')}; inside LCVN-WM "
                f"k={wm_cfg.context}"
                + "".join(f", without {w}" for w in without)
                + (", GT phase only (behaviour cloning, no WM phase)" if bc_only else "")
                + "."
            )
        return m

    def header_extra(self) -> dict[str, Any]:
        self.load()
        return {**super().header_extra(), "model": self.info}
