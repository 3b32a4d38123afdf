"""LCVN-Uni, tiny preset: bin tokenizer + patch VQ + word vocabulary + a tiny causal LM, one module.

One training sample is one step k of one trajectory (the release's ``_prepare_instruction_sample``):
the prompt shows the start frame and frame k (and frame k-1 when ``context_frames=2``), the start pose
and the instruction; the target is the action a_k (frame k -> k+1) as bin tokens followed by frame
k+1's image tokens, or ``Stop`` followed by frame k again at the last frame. The loss is the released
joint objective (``losses.uni_loss``). Actions are the benchmark's agent-frame (dx, dy, dyaw): the
release's prompt defines them so, while its loader takes world-frame differences (docs/models.md).
"""

from __future__ import annotations

import random
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import torch
from huggingface_hub import PyTorchModelHubMixin
from torch import nn

from lcvn_bench.errors import ConfigError
from lcvn_bench.models.uni.action_tokens import DIMS, ActionBinTokenizer, BinSpec
from lcvn_bench.models.uni.decoding import StepGrammar, StepOutput, decode_images_forced, decode_step
from lcvn_bench.models.uni.losses import IGNORE, codebook_distances, uni_loss
from lcvn_bench.models.uni.prompt import PromptConfig, build_prompt, target_text
from lcvn_bench.models.uni.tiny_lm import TinyCausalLM, TinyLMConfig
from lcvn_bench.models.uni.vocab import BOS, EOI, EOS, PAD, UniVocab
from lcvn_bench.models.uni.vq import PatchKMeansVQ


@dataclass(frozen=True)
class UniConfig:
    """Every setting of the tiny preset (saved with the checkpoint)."""

    # model
    d_model: int = 96
    n_layers: int = 3
    n_heads: int = 4
    d_ff: int = 384
    dropout: float = 0.0
    # image tokenizer
    vq_image_size: int = 32
    vq_patch: int = 8
    vq_codes: int = 256
    # action bins (the release's vocabulary by default)
    dxy_range: tuple[float, float] = (-2.46, 2.46)
    dyaw_range: tuple[float, float] = (-2.82, 2.82)
    bin_step: float = 0.01
    exact_multiples: bool = False
    # prompt
    template: str = "compact"
    context_frames: int = 1
    use_instruction: bool = True
    # loss
    smoothing: float = 0.1
    imagine_weight: float = 1.0
    imagine_squared: bool = False  # False: Euclidean, as released; True: squared, as the paper writes
    # augmentation: 0..N VQ encode->decode round trips of the input frames (the release uses 8)
    vq_round_trips: int = 0
    # inference
    max_steps: int = 26  # the release's rollout cap
    instruction_words: int = 48  # longer instructions are cut (the tiny model's context is short)
    # the word vocabulary (filled by LcvnUni.create from the prompt template and training instructions)
    words: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        PromptConfig(self.template, self.context_frames, self.use_instruction)  # validates
        if self.vq_round_trips < 0:
            raise ConfigError(f"vq_round_trips must be >= 0 (got {self.vq_round_trips})")

    def bin_spec(self) -> BinSpec:
        return BinSpec(self.dxy_range, self.dyaw_range, self.bin_step, self.bin_step, self.exact_multiples)

    def prompt(self) -> PromptConfig:
        return PromptConfig(self.template, self.context_frames, self.use_instruction)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> UniConfig:
        d = dict(d)
        for k in ("dxy_range", "dyaw_range", "words"):
            if k in d:
                d[k] = tuple(d[k])
        return UniConfig(**d)

    def vocab(self) -> UniVocab:
        return UniVocab(self.words, tuple(ActionBinTokenizer(self.bin_spec()).vocabulary), self.vq_codes)


@dataclass
class UniTrajectory:
    """One trajectory as LCVN-Uni trains on it: frame codes, agent-frame actions, instructions."""

    id: str
    codes: torch.Tensor  # (T, tokens_per_frame) int64
    actions: np.ndarray  # (T - 1, 3)
    instructions: dict[str, str]
    small: torch.Tensor | None = None  # (T, 3, S, S) frames at the VQ's size, for the round-trip augmentation


class LcvnUni(
    nn.Module,
    PyTorchModelHubMixin,
    library_name="lcvn-bench",
    tags=["lcvn", "lcvn-uni", "autoregressive"],
    repo_url="https://github.com/F1y1113/LCVN",
):
    """The tiny LCVN-Uni. Build with ``LcvnUni.create(config, train_frames, texts)``."""

    def __init__(self, config: UniConfig) -> None:
        super().__init__()
        if isinstance(config, dict):  # config.json read without the dataclass annotation
            config = UniConfig.from_dict(config)
        self.config = config
        vocab = config.vocab()
        self.vocab = vocab
        self.bins = ActionBinTokenizer(config.bin_spec())
        self.vq = PatchKMeansVQ(config.vq_image_size, config.vq_patch, config.vq_codes)
        lm = TinyLMConfig(
            vocab_size=vocab.size,
            d_model=config.d_model,
            n_layers=config.n_layers,
            n_heads=config.n_heads,
            d_ff=config.d_ff,
            max_len=self.max_len(),
            dropout=config.dropout,
        )
        self.lm = TinyCausalLM(lm)
        self.grammar = StepGrammar.for_vocab(vocab, self.bins, self.vq.tokens_per_frame)
        self._prefix_cache: tuple[tuple[int, ...], Any] | None = None  # (ids, KV cache) of the prompt prefix
        self.bin_ids = [torch.tensor([vocab.id_of(t) for t in self.bins.dim_tokens(d)]) for d in DIMS]

    # --- construction -------------------------------------------------------------------------

    @staticmethod
    def create(
        config: UniConfig, train_frames: np.ndarray | torch.Tensor, texts: Iterable[str], *, seed: int = 0
    ) -> LcvnUni:
        """Fit the VQ on ``train_frames`` and build the word vocabulary from ``texts`` (+ the template).

        ``train_frames``: (N, H, W, 3) uint8, or (N, 3, S, S) floats in [0, 1] at the VQ's size.
        """
        base = [
            build_prompt(
                config.prompt(),
                start_pose=(0, 0, 0),
                dxy_range=config.dxy_range,
                dyaw_range=config.dyaw_range,
                instruction="x",
            ),
            "Move by dx: , dy: , dyaw: Stop",
        ]
        words = UniVocab.build([*base, *texts], (), config.vq_codes).words
        torch.manual_seed(seed)
        model = LcvnUni(replace(config, words=words))
        model.vq.fit(train_frames, seed=seed)
        return model

    def distances(self) -> torch.Tensor:
        """L_imagine's (K, K) codebook distance matrix D, from the (fitted or loaded) VQ codebook."""
        return codebook_distances(self.vq.codebook(), squared=self.config.imagine_squared)

    def max_len(self) -> int:
        t = self.config.vq_image_size // self.config.vq_patch
        per_image = t * t + 2
        return 400 + 600 * (self.config.template == "release") + per_image * (self.config.context_frames + 2)

    def describe(self) -> dict[str, Any]:
        d = asdict(self.config)
        d["words"] = len(self.config.words)
        return {
            "config": d,
            "parameters": sum(p.numel() for p in self.lm.parameters()),
            "vocab": self.vocab.size,
        }

    # --- samples ------------------------------------------------------------------------------

    def prompt_ids(self, instruction: str, images: Sequence[torch.Tensor]) -> list[int]:
        c = self.config
        if not c.use_instruction:
            instruction = ""
        instruction = " ".join(instruction.split()[: c.instruction_words])
        text = build_prompt(
            c.prompt(),
            start_pose=(0.0, 0.0, 0.0),
            dxy_range=c.dxy_range,
            dyaw_range=c.dyaw_range,
            instruction=instruction,
        )
        return [BOS, *self.vocab.encode(text, images)]

    def context_images(self, codes: torch.Tensor, k: int) -> list[torch.Tensor]:
        """The prompt's frames of step k: start, [previous,] current."""
        imgs = [codes[0]]
        if self.config.context_frames == 2:
            imgs.append(codes[max(k - 1, 0)])
        imgs.append(codes[k])
        return imgs

    def sample(
        self, traj: UniTrajectory, k: int, instruction: str, rng: random.Random | None = None
    ) -> tuple[list[int], list[int]]:
        """(input ids, labels) of step k; labels are -100 on the prompt."""
        codes = traj.codes
        if rng is not None and self.config.vq_round_trips and traj.small is not None:
            n = rng.randint(0, self.config.vq_round_trips)
            if n:  # the input frames only; the target stays the frame's own codes
                idx = sorted({0, max(k - 1, 0), k})
                codes = codes.clone()
                codes[idx] = self.vq.encode(self.vq.round_trip(traj.small[idx], n))
        prompt = self.prompt_ids(
            instruction if self.config.use_instruction else "", self.context_images(codes, k)
        )
        last = k >= len(codes) - 1
        action = None if last else traj.actions[k]
        nxt = codes[k] if last else codes[k + 1]
        target = [*self.vocab.encode(target_text(self.bins.action_text(action)), [nxt]), EOS]
        return prompt + target, [IGNORE] * len(prompt) + target

    @staticmethod
    def collate(samples: Sequence[tuple[list[int], list[int]]]) -> dict[str, torch.Tensor]:
        """Right-padded batch (causal attention never lets a real token see the padding after it)."""
        n = max(len(s[0]) for s in samples)
        ids = torch.full((len(samples), n), PAD, dtype=torch.long)
        labels = torch.full((len(samples), n), IGNORE, dtype=torch.long)
        for i, (x, y) in enumerate(samples):
            ids[i, : len(x)] = torch.tensor(x)
            labels[i, : len(y)] = torch.tensor(y)
        return {"input_ids": ids, "labels": labels}

    # --- training -----------------------------------------------------------------------------

    def loss(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The released joint loss; the head is applied at the label positions only (same value, cheaper)."""
        h, _ = self.lm.hidden(batch["input_ids"])
        labels = batch["labels"][:, 1:]
        active = labels != IGNORE
        logits = self.lm.lm_head(h[:, :-1][active])
        return uni_loss(
            logits,
            labels[active],
            bin_ids=self.bin_ids,
            image_offset=self.vocab.image_offset,
            distances=self.distances(),
            smoothing=self.config.smoothing,
            imagine_weight=self.config.imagine_weight,
            shifted=True,
        )

    # --- inference ----------------------------------------------------------------------------

    def _forced(self, action: Sequence[float]) -> tuple[int, int, int]:
        toks = self.bins.encode(action)
        return (self.vocab.id_of(toks[0]), self.vocab.id_of(toks[1]), self.vocab.id_of(toks[2]))

    def _prefix(self, prompt: list[int]) -> tuple[int, Any]:
        """(length, KV cache) of the prompt up to the start frame's <eoi>: the same at every step of
        an episode, so it is computed once and reused (the cache of the last prefix is kept)."""
        if EOI not in prompt:
            return 0, None
        key = tuple(prompt[: prompt.index(EOI) + 1])
        if self._prefix_cache is None or self._prefix_cache[0] != key:
            with torch.no_grad():
                _, cache = self.lm(torch.tensor([list(key)]))
            self._prefix_cache = (key, cache)
        return len(key), self._prefix_cache[1]

    def step(
        self,
        instruction: str,
        images: Sequence[torch.Tensor],
        *,
        forced_action: Sequence[float] | None = None,
        use_cache: bool = True,
    ) -> StepOutput:
        """Decode one step ("predict both") from the prompt's frames; ``forced_action`` teacher-forces it."""
        forced = None if forced_action is None else self._forced(forced_action)
        prompt = self.prompt_ids(instruction, images)
        if not use_cache:
            return decode_step(self.lm, prompt, self.grammar, use_cache=False, forced_bins=forced)
        cut, cache = self._prefix(prompt)
        return decode_step(
            self.lm, prompt[cut:], self.grammar, cache=cache, prefix_ids=prompt[:cut], forced_bins=forced
        )

    def imagine(
        self,
        instruction: str,
        image_sets: Sequence[Sequence[torch.Tensor]],
        actions: Sequence[Sequence[float]],
    ) -> torch.Tensor:
        """Image codes (B, tokens) of B teacher-forced steps of one episode, decoded as one batch."""
        prompts = [self.prompt_ids(instruction, imgs) for imgs in image_sets]
        if not prompts:
            return torch.zeros(0, self.vq.tokens_per_frame, dtype=torch.long)
        cut, cache = self._prefix(prompts[0])
        return decode_images_forced(
            self.lm,
            [p[cut:] for p in prompts],
            self.grammar,
            [self._forced(a) for a in actions],
            cache=cache,
            prefix_ids=prompts[0][:cut],
        )

    def action_of(self, out: StepOutput) -> list[float] | None:
        """The decoded step's [dx, dy, dyaw] (None for Stop)."""
        if out.stop or out.bin_ids is None:
            return None
        return self.bins.decode([self.vocab.piece(i) for i in out.bin_ids])
