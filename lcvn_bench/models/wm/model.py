"""LCVN-WM: LDiT trained with diffusion forcing (v-prediction, fused min-SNR), sampled by per-frame DDIM.

``LCVNWorldModel`` holds the trainable parts (backbone, action encoder, text projection); the
frozen text encoder and the latent codec are named in the config and built on demand (never
saved). Every trainable parameter is saved (``checkpoint.py``).

Tensor contract (models.md §4.2): ``frames`` (B, T = k + 1, C, H, W) standardised latents;
``actions`` (B, T, 4) [dx, dy, dyaw, dt] per frame (alignment: ``data.py``); noise levels (B, T)
int in [0, 999], -1 = clean context (fed as 0); text (B, D_txt) pooled -> (B, 1, hidden).
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import torch
from huggingface_hub import PyTorchModelHubMixin
from torch import nn

from lcvn_bench.errors import ConfigError
from lcvn_bench.models.common import diffusion as D
from lcvn_bench.models.common.embeddings import make_action_encoder
from lcvn_bench.models.common.schedule import NoiseSchedule, ddim_noise_levels
from lcvn_bench.models.wm.ldit import LDiT


@dataclass(frozen=True)
class WMConfig:
    """Everything that defines a world model; saved as the checkpoint's config.json."""

    hidden: int = 96
    depth: int = 4
    heads: int = 4
    mlp_ratio: float = 4.0
    patch: int = 4
    context: int = 2  # k context frames (the release: 4; k in {1, 2, 4})
    language_layers: tuple[int, ...] = (1, 3)
    use_language: bool = True
    # false: the time input (the dt channel of every frame's condition) is zeroed, the paper's
    # "without time" ablation. The target is always the next frame at a constant dt here, so on the
    # demo this removes a constant input, not information (docs/models.md, LCVN-AC results).
    use_time: bool = True
    text_encoder: str = "minilm"  # clip | minilm | hashing (text.py)
    text_dim: int = 384
    text_model: str = ""  # weights of the text encoder ("" = its default)
    codec: str = "pixels"  # pixels | sd-vae (latent.py)
    # tiny: 16 px RGB frames, no unshuffle, so a patch-4 token holds 4*4*3 = 48 values, under the
    # width of 96. 32 px frames unshuffled to 12 channels gave 192-value tokens, which the 96-wide
    # embedding could not carry through: the v-prediction lost the noise at mid levels and DDIM-4
    # one-step MSE was 0.33 against copy-last's 0.017 (0.0151 vs 0.0112 with 16 px; docs/models.md)
    latent_channels: int = 3
    latent_size: int = 16
    pixel_size: int = 16  # pixels codec: frame size before unshuffle
    pixel_unshuffle: int = 1
    codec_model: str = ""  # sd-vae codec: AutoencoderKL folder or Hub id
    action_encoding: str = "released"  # released (MLPConditionEncoder) | paper (sin-cos + MLP)
    alignment: str = "causal"  # causal | released (one-step lag)
    # given: every frame of the window is conditioned on the action into it, as the release's data
    # does; a frame whose action is unknown (before the trajectory, or the context of a one-step
    # query, which carries only the target's action) gets an all-zero row, dt included, so the dt
    # entry marks a known action. zero: only the target frame's action (the context rows zeroed).
    context_actions: str = "given"
    # given: the share of training windows whose context actions are dropped (zeroed), so that the
    # one-step query (only the target's action known) is a case the model was trained on
    context_action_dropout: float = 0.5
    # per-dimension statistics of [dx, dy, dyaw] over the training split's actions (``train wm``
    # fills them in): the encoder sees (a - mean) / std. The release feeds raw metres and radians
    # (0.3 m and 0.05 rad steps), which reached the network as an embedding ~100x smaller than
    # the noise level's (docs/models.md, conditioning probe)
    action_mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    action_std: tuple[float, float, float] = (1.0, 1.0, 1.0)
    # released: the encoder's output divided by sqrt(hidden), as MLPConditionEncoder; unit: not
    # divided, so the action embedding is of the noise-level embedding's size (the tiny preset)
    action_scale: str = "released"
    # frame: every frame of the window is diffused as it is (the release). change: every frame after
    # the first as its change from the frame before, divided by ``change_std`` (the training split's
    # std of one-step latent changes, set by ``train wm``), so the diffused target is the motion at
    # unit scale and copy-last is the zero target: the action decides the target at every noise
    # level instead of a change of ~0.1 std hidden under the noise at all but the lowest levels
    # (measured: docs/models.md, LCVN-WM results)
    target: str = "frame"
    change_std: float = 1.0
    residual: str = "released"  # released (DFoT's) | standard (DiT's)
    noise: str = "diffusion_forcing"  # diffusion_forcing (independent level per frame) | clean_context
    # the share of training windows whose target frame is drawn at the top level (pure noise): the
    # level where the first DDIM step predicts the mean change from the context and the action
    # alone. Under uniform levels the network learns to denoise and leaves the mean at copy-last;
    # trained at the top level alone it learns it (measured: docs/models.md, LCVN-WM results)
    top_level_share: float = 0.0
    timesteps: int = 1000
    snr_clip: float = 5.0
    cum_snr_decay: float = 0.9
    noise_clip: float = 20.0
    dt: float = 0.1
    ddim_steps: int = 10

    def __post_init__(self) -> None:
        object.__setattr__(self, "language_layers", tuple(int(i) for i in self.language_layers))
        for key in ("action_mean", "action_std"):
            value = tuple(float(v) for v in getattr(self, key))
            if len(value) != 3:
                raise ConfigError(f"wm: {key} needs 3 values (dx, dy, dyaw), got {len(value)}")
            object.__setattr__(self, key, value)
        if not self.change_std > 0:
            raise ConfigError(f"wm: change_std must be positive (got {self.change_std})")
        if min(self.action_std) <= 0:
            raise ConfigError(f"wm: action_std must be positive (got {self.action_std})")
        if not 0.0 <= self.top_level_share <= 1.0:
            raise ConfigError(f"wm: top_level_share must be in [0, 1] (got {self.top_level_share})")
        if not 0.0 <= self.context_action_dropout <= 1.0:
            raise ConfigError(
                f"wm: context_action_dropout must be in [0, 1] (got {self.context_action_dropout})"
            )
        choices = {
            "action_encoding": ("released", "paper"),
            "alignment": ("causal", "released"),
            "context_actions": ("zero", "given"),
            "action_scale": ("released", "unit"),
            "target": ("frame", "change"),
            "residual": ("released", "standard"),
            "noise": ("diffusion_forcing", "clean_context"),
            "codec": ("pixels", "sd-vae"),
            "text_encoder": ("clip", "minilm", "hashing"),
        }
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ConfigError(f"wm: {key}={getattr(self, key)!r}, expected one of {', '.join(allowed)}")
        token = self.patch * self.patch * self.latent_channels
        if token > self.hidden:
            # measured on the demo: a v-prediction cannot carry its input's noise through a
            # narrower embedding, and every DDIM step then makes the sample worse (docs/models.md)
            raise ConfigError(
                f"wm: a token holds patch^2 x latent_channels = {token} values, "
                f"more than hidden={self.hidden}",
                hint="use a smaller patch, fewer latent channels or a wider model",
            )
        if not 1 <= self.context <= 4:
            raise ConfigError(f"wm: context must be in 1..4 (got {self.context})")
        if self.use_language and any(not 0 <= i < self.depth for i in self.language_layers):
            raise ConfigError(f"wm: language_layers {self.language_layers} outside 0..{self.depth - 1}")

    @property
    def frames(self) -> int:
        return self.context + 1


#: The presets, one line each. tiny trains on the demo on CPU in minutes (16 px pixels codec,
#: MiniLM text, the change target, a unit-scale action embedding, DiT's residual, clean context,
#: half of the targets at pure noise, one DDIM step: the measured recipe under which it predicts
#: with its action, docs/models.md, LCVN-WM results). S/B/L use DiT's standard
#: widths and depths with CA at d/4, d/2, 3d/4; XL is the release's configuration (CA at 7/14/21).
#: Every full preset works on SD-VAE 4x32x32 latents with patch 2, k = 4 and CLIP ViT-B/32 text.
PRESETS: dict[str, WMConfig] = {
    "tiny": WMConfig(action_scale="unit", target="change", residual="standard", noise="clean_context",
                     top_level_share=0.5, ddim_steps=1),
    "S": WMConfig(hidden=384, depth=12, heads=6, language_layers=(3, 6, 9), patch=2, context=4,
                  codec="sd-vae", latent_channels=4, latent_size=32, text_encoder="clip", text_dim=512),
    "B": WMConfig(hidden=768, depth=12, heads=12, language_layers=(3, 6, 9), patch=2, context=4,
                  codec="sd-vae", latent_channels=4, latent_size=32, text_encoder="clip", text_dim=512),
    "L": WMConfig(hidden=1024, depth=24, heads=16, language_layers=(6, 12, 18), patch=2, context=4,
                  codec="sd-vae", latent_channels=4, latent_size=32, text_encoder="clip", text_dim=512),
    "XL": WMConfig(hidden=1152, depth=28, heads=16, language_layers=(7, 14, 21), patch=2, context=4,
                   codec="sd-vae", latent_channels=4, latent_size=32, text_encoder="clip", text_dim=512),
}  # fmt: skip


def preset_name(config: WMConfig) -> str:
    """The preset ``config`` was built from, up to the options that name a variant (k, the
    ablations, sampling steps); "custom" when it matches none."""
    for name, base in PRESETS.items():
        variant = replace(
            base,
            context=config.context,
            use_language=config.use_language,
            use_time=config.use_time,
            ddim_steps=config.ddim_steps,
            action_mean=config.action_mean,  # statistics of the training data, not of the preset
            action_std=config.action_std,
            change_std=config.change_std,
            language_layers=config.language_layers if not config.use_language else base.language_layers,
        )
        if variant == config:
            return name
    return "custom"


def preset_config(preset: str, options: dict[str, Any] | None = None) -> WMConfig:
    """The preset's config with ``options`` (strings allowed, e.g. from ``--option use_language=false``)."""
    from lcvn_bench.predictors.options import parse_config

    if preset not in PRESETS:
        raise ConfigError(f"unknown wm preset {preset!r}", hint=f"choose one of {', '.join(PRESETS)}")
    base = PRESETS[preset]
    if not options:
        return base
    parsed = parse_config(WMConfig, {k: v for k, v in options.items() if k != "language_layers"}, what="wm")
    given = {f.name: getattr(parsed, f.name) for f in fields(WMConfig) if f.name in options}
    if "language_layers" in options:
        raw = options["language_layers"]
        given["language_layers"] = (
            tuple(int(v) for v in str(raw).split(",") if v.strip()) if isinstance(raw, str) else raw
        )
    return replace(base, **given)


class LCVNWorldModel(
    nn.Module,
    PyTorchModelHubMixin,
    library_name="lcvn-bench",
    tags=["lcvn", "world-model", "diffusion-forcing"],
):
    """LDiT + action encoder + text projection; ``loss(batch)`` for training, ``sample`` for frames."""

    def __init__(self, config: WMConfig) -> None:
        super().__init__()
        if isinstance(config, dict):  # config.json read without the dataclass annotation
            config = WMConfig(**config)
        self.config = config
        c = config
        self.ldit = LDiT(
            channels=c.latent_channels,
            size=c.latent_size,
            patch=c.patch,
            frames=c.frames,
            hidden=c.hidden,
            depth=c.depth,
            heads=c.heads,
            mlp_ratio=c.mlp_ratio,
            language_layers=c.language_layers if c.use_language else (),
            residual=c.residual,  # type: ignore[arg-type]
        )
        self.action_encoder = make_action_encoder(
            c.action_encoding,  # type: ignore[arg-type]
            c.hidden,
            divide=c.action_scale == "released",
        )
        self.register_buffer("action_mean", torch.tensor(c.action_mean), persistent=False)
        self.register_buffer("action_std", torch.tensor(c.action_std), persistent=False)
        self.text_projection: nn.Module | None = None
        if c.use_language:
            self.text_projection = nn.Sequential(
                nn.Linear(c.text_dim, c.hidden),
                nn.LayerNorm(c.hidden),
                nn.SiLU(),
                nn.Linear(c.hidden, c.hidden),
            )
        self.schedule = NoiseSchedule.cosine(c.timesteps)
        self._text_encoder: Any = None

    # ---------------------------------------------------------------------------------------------
    # conditioning

    def text_encoder(self) -> Any:
        from lcvn_bench.models.common.text import make_text_encoder

        if self._text_encoder is None:
            self._text_encoder = make_text_encoder(
                self.config.text_encoder, self.config.text_dim, self.config.text_model
            )
        return self._text_encoder

    def embed_text(self, instructions: list[str] | None) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """(text context (B, 1, hidden), mask (B,)) or (None, None) without language / instructions."""
        if self.text_projection is None or not instructions or not any(instructions):
            return None, None
        device = next(self.parameters()).device
        emb = self.text_encoder().encode(instructions).to(device)
        mask = torch.tensor([bool(t) for t in instructions], device=device)
        return self.text_projection(emb)[:, None], mask

    def condition(self, actions: torch.Tensor) -> torch.Tensor:
        """(B, T, 4) [dx, dy, dyaw, dt] -> (B, T, hidden).

        A row with dt > 0 is a known action: its moves are standardised by the training split's
        statistics; a row with dt = 0 (unknown: padding, a one-step query's context) stays all-zero.
        Context rows are zeroed under ``context_actions=zero``. ``use_time=false`` zeroes the dt
        entry; every row is then standardised (unknown rows read as a stop, the ablation's price).
        """
        if self.config.context_actions == "zero":
            actions = torch.cat([torch.zeros_like(actions[:, :-1]), actions[:, -1:]], dim=1)
        dt = actions[..., 3:4]
        if not self.config.use_time:  # no dt input, so nothing marks a row unknown: all are moves
            dt = torch.zeros_like(dt)
            known = torch.ones_like(dt, dtype=torch.bool)
        else:
            known = dt > 0
        mean, std = self.action_mean, self.action_std
        assert isinstance(mean, torch.Tensor) and isinstance(std, torch.Tensor)  # buffers
        moves = torch.where(known, (actions[..., :3] - mean) / std, 0.0)
        return self.action_encoder(torch.cat([moves, dt], dim=-1))

    def to_diffused(self, frames: torch.Tensor) -> torch.Tensor:
        """Latents (B, T, C, H, W) as the model diffuses them: as they are, or (``target=change``)
        the first frame and then each frame's change from the one before, over ``change_std``."""
        if self.config.target == "frame":
            return frames
        return torch.cat([frames[:, :1], (frames[:, 1:] - frames[:, :-1]) / self.config.change_std], dim=1)

    def forward(
        self,
        x: torch.Tensor,
        k: torch.Tensor,
        actions: torch.Tensor,
        text: torch.Tensor | None = None,
        text_mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """v-prediction for latents ``x`` at levels ``k`` (-1 is fed as 0, as the release)."""
        return self.ldit(x, k.clamp(min=0), self.condition(actions), text, text_mask)

    # ---------------------------------------------------------------------------------------------
    # training

    def training_levels(self, b: int, t: int, device: torch.device) -> torch.Tensor:
        """(B, T) noise levels of a training batch: uniform per frame (diffusion forcing), the
        target at the top level in a ``top_level_share`` of the windows, context clean (-1) under
        ``noise=clean_context``."""
        k = torch.randint(0, self.config.timesteps, (b, t), device=device)
        if self.config.top_level_share > 0:  # drawn only then: the other presets' draws stay as they were
            top = torch.rand(b, device=device) < self.config.top_level_share
            k[:, -1] = torch.where(top, self.config.timesteps - 1, k[:, -1])
        if self.config.noise == "clean_context":
            k[:, :-1] = -1
        return k

    def loss_weights(self, k: torch.Tensor) -> torch.Tensor:
        """(B, T) fused min-SNR weights of levels ``k``; clean context (-1) frames get 0 and are not
        trained, but the target's weight is fused with them as the level-0 frames the model sees
        (weighed alone, a target at the top level, SNR 0, would get weight 0)."""
        sched = self.schedule.to(k.device)
        w = D.fused_min_snr_weights(sched, k.clamp(min=0), self.config.snr_clip, self.config.cum_snr_decay)
        return torch.where(k < 0, 0.0, w)

    def loss(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        """Diffusion-forcing v-loss with fused min-SNR weights over every frame of the window."""
        x0 = self.to_diffused(batch["frames"])  # (B, T, C, H, W)
        b, t = x0.shape[:2]
        sched = self.schedule.to(x0.device)
        k = self.training_levels(b, t, x0.device)
        noise = torch.randn_like(x0).clamp(-self.config.noise_clip, self.config.noise_clip)
        x_k = D.q_sample(sched, x0, k, noise)
        text, mask = self.embed_text(batch.get("instruction"))
        actions = batch["actions"]
        if self.config.context_actions == "given" and self.config.context_action_dropout > 0:
            drop = torch.rand(b, device=x0.device) < self.config.context_action_dropout
            context = torch.ones_like(actions[..., :1], dtype=torch.bool)
            context[:, -1] = False  # the target's action is always given
            actions = torch.where(drop[:, None, None] & context, 0.0, actions)
        v_hat = self(x_k, k, actions, text, mask)
        err = (v_hat - D.v_target(sched, x0, k, noise)).pow(2).mean(dim=(2, 3, 4))  # (B, T)
        w = self.loss_weights(k)
        target_only = self.config.noise == "clean_context"  # the context is not trained
        loss = (err[:, -1] * w[:, -1]).mean() if target_only else (err * w).mean()
        return {"loss": loss, "mse_v": err.mean().detach(), "mse_v_target": err[:, -1].mean().detach()}

    # ---------------------------------------------------------------------------------------------
    # sampling

    @torch.no_grad()
    def sample_next(
        self,
        context: torch.Tensor,
        actions: torch.Tensor,
        instructions: list[str] | None = None,
        *,
        steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """The next frame's latent (B, C, H, W) from ``context`` (B, k, C, H, W) and ``actions`` (B, k+1, 4).

        DDIM (eta = 0) over levels ``linspace(-1, T-1, S+1)`` for the target; context frames stay
        clean (-1) and are never updated: DFoT's ``full_sequence`` schedule with one noisy frame.
        """
        sched = self.schedule.to(context.device)
        b = context.shape[0]
        target = torch.randn(
            (b, *context.shape[2:]), device=context.device, dtype=context.dtype, generator=generator
        ).clamp(-self.config.noise_clip, self.config.noise_clip)
        x = torch.cat([self.to_diffused(context), target[:, None]], dim=1)
        text, mask = self.embed_text(instructions)
        levels = ddim_noise_levels(steps or self.config.ddim_steps, self.config.timesteps).to(context.device)
        ctx = torch.full((b, context.shape[1]), -1, device=context.device, dtype=torch.long)
        for cur, nxt in itertools.pairwise(levels):
            k = torch.cat([ctx, cur.expand(b, 1)], dim=1)
            k_next = torch.cat([ctx, nxt.expand(b, 1)], dim=1)
            v = self(x, k, actions, text, mask)
            x = D.ddim_step(sched, x, k, k_next, v)
        if self.config.target == "change":
            return context[:, -1] + self.config.change_std * x[:, -1]
        return x[:, -1]

    def describe(self) -> dict[str, Any]:
        n = sum(p.numel() for p in self.parameters())
        return {"config": asdict(self.config), "parameters": n}
