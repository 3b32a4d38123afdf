"""LCVN-AC networks (the LUMOS-derived agent of lcvn-ac ``behavior_models/**``), sizes from ``ACConfig``.

Shapes: B batch, H window length, D = latent_dim (flattened WM latent), E = text_dim, P = plan_dim.

- ``CodeEncoder``       (.., D) -> (.., code_dim)        per frame, on the raw flattened latent
- ``LanguageGoal``      (B, E)  -> (B, goal_dim)
- ``PlanRecognition``   (B, H, code_dim) -> Normal over (B, P), seq_feat (B, seq_feat_dim)  ("expert")
- ``PlanProposal``      (B, code_dim), (B, goal_dim) -> Normal over (B, P)                  ("learner")
- ``TanhGaussianActor`` [latent; goal; plan] -> Normal over pre-tanh z (B, A); a = tanh(z) * scale
- ``Critic``            [latent; goal; plan] -> (B,)
- ``ClipProjection``    seq_feat, goal -> (B, proj_dim) each, plus the learnable logit scale
- ``StopHead``          [code; goal; plan; step features] -> stop logit (B,)  (not in the release)
"""

from __future__ import annotations

import itertools
import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.distributions import Normal

from lcvn_bench.models.ac.config import ACConfig


def _mlp(
    sizes: list[int], act: type[nn.Module], *, layer_norm: bool = False, ln_eps: float = 1e-5
) -> nn.Sequential:
    """Linear (+ LayerNorm) + activation for every consecutive pair of ``sizes``."""
    layers: list[nn.Module] = []
    for n_in, n_out in itertools.pairwise(sizes):
        layers.append(nn.Linear(n_in, n_out))
        if layer_norm:
            layers.append(nn.LayerNorm(n_out, eps=ln_eps))
        layers.append(act())
    return nn.Sequential(*layers)


def gaussian_from(params: Tensor) -> Normal:
    """``Normal(mu, softplus(s) + 1e-4)`` from the concatenated (mu, s) of a plan head."""
    mu, s = params.chunk(2, dim=-1)
    return Normal(mu, F.softplus(s) + 1e-4)


class CodeEncoder(nn.Module):
    """``CodeNetwork``: latent -> hidden (ReLU) -> code -> LayerNorm."""

    def __init__(self, cfg: ACConfig) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(cfg.latent_dim, cfg.code_hidden),
            nn.ReLU(),
            nn.Linear(cfg.code_hidden, cfg.code_dim),
            nn.LayerNorm(cfg.code_dim),
        )

    def forward(self, latent: Tensor) -> Tensor:  # (.., D) -> (.., code_dim)
        return self.net(latent)


class LanguageGoal(nn.Module):
    """Instruction embedding -> goal_layers x (Linear, ReLU) -> goal_dim (ReLU) -> LayerNorm."""

    def __init__(self, cfg: ACConfig) -> None:
        super().__init__()
        sizes = [cfg.text_dim] + [cfg.goal_hidden] * cfg.goal_layers + [cfg.goal_dim]
        self.net = nn.Sequential(_mlp(sizes, nn.ReLU), nn.LayerNorm(cfg.goal_dim))

    def forward(self, text: Tensor) -> Tensor:  # (B, E) -> (B, goal_dim)
        return self.net(text)


class PlanRecognition(nn.Module):
    """The "expert" plan encoder: a transformer over the window's codes, mean-pooled, -> Normal."""

    def __init__(self, cfg: ACConfig) -> None:
        super().__init__()
        self.pos = nn.Parameter(torch.zeros(1, cfg.recognition_max_len, cfg.code_dim))
        layer = nn.TransformerEncoderLayer(
            cfg.code_dim,
            cfg.recognition_heads,
            cfg.recognition_ff,
            cfg.recognition_dropout,
            batch_first=True,
        )
        self.encoder = nn.TransformerEncoder(layer, cfg.recognition_layers, enable_nested_tensor=False)
        self.to_feat = nn.Linear(cfg.code_dim, cfg.seq_feat_dim)
        self.head = nn.Linear(cfg.seq_feat_dim, 2 * cfg.plan_dim)

    def forward(self, codes: Tensor) -> tuple[Normal, Tensor]:  # (B, H, code) -> Normal (B, P), (B, F)
        x = self.encoder(codes + self.pos[:, : codes.shape[1]])
        seq_feat = self.to_feat(x).mean(dim=1)
        return gaussian_from(self.head(seq_feat)), seq_feat


class PlanProposal(nn.Module):
    """The "learner" plan encoder: [code(s0); goal] -> layers x (Linear, ReLU) -> Normal."""

    def __init__(self, cfg: ACConfig) -> None:
        super().__init__()
        sizes = [cfg.code_dim + cfg.goal_dim] + [cfg.proposal_hidden] * cfg.proposal_layers
        self.net = nn.Sequential(_mlp(sizes, nn.ReLU), nn.Linear(cfg.proposal_hidden, 2 * cfg.plan_dim))

    def forward(self, code0: Tensor, goal: Tensor) -> Normal:
        return gaussian_from(self.net(torch.cat([code0, goal], dim=-1)))


def tanh_log_det(z: Tensor) -> Tensor:
    """log(1 - tanh(z)^2), in the overflow-free form 2 (log 2 - z - softplus(-2 z))."""
    return 2.0 * (math.log(2.0) - z - F.softplus(-2.0 * z))


class TanhGaussianActor(nn.Module):
    """``GaussianDecoder``: a = tanh(z) * scale with z ~ N(mean, exp(log_std)), log_std in [min, max]."""

    def __init__(self, cfg: ACConfig) -> None:
        super().__init__()
        n_in = cfg.latent_dim + cfg.goal_dim + cfg.plan_dim
        self.trunk = _mlp(
            [n_in] + [cfg.actor_hidden] * cfg.actor_layers, nn.ELU, layer_norm=True, ln_eps=1e-3
        )
        self.mean = nn.Linear(cfg.actor_hidden, cfg.action_dim)
        self.log_std = nn.Linear(cfg.actor_hidden, cfg.action_dim)
        self.log_std_min, self.log_std_max = cfg.log_std_min, cfg.log_std_max
        self.register_buffer("scale", torch.tensor(cfg.action_scale, dtype=torch.float32))

    def forward(self, latent: Tensor, goal: Tensor, plan: Tensor) -> Normal:
        """The distribution of the pre-tanh action z."""
        h = self.trunk(torch.cat([latent, goal, plan], dim=-1))
        t = torch.tanh(self.log_std(h))
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (t + 1.0)
        return Normal(self.mean(h), log_std.exp())

    def squash(self, z: Tensor) -> Tensor:
        scale: Tensor = self.scale  # type: ignore[assignment]
        return torch.tanh(z) * scale

    def log_prob(self, dist: Normal, z: Tensor) -> Tensor:
        """log density of a = tanh(z) * scale, summed over action dims: change of variables through
        tanh and the scale (the release drops the constant log(scale), which leaves gradients alike)."""
        scale: Tensor = self.scale  # type: ignore[assignment]
        return (dist.log_prob(z) - tanh_log_det(z) - torch.log(scale)).sum(dim=-1)

    def sample(self, dist: Normal, *, deterministic: bool = False) -> tuple[Tensor, Tensor]:
        """(z, a): reparameterised sample, or the mean (deterministic) in pre-tanh space."""
        z = dist.mean if deterministic else dist.rsample()
        return z, self.squash(z)


class Critic(nn.Module):
    """[latent; goal; plan] -> layers x (Linear, LayerNorm, ELU) -> value."""

    def __init__(self, cfg: ACConfig) -> None:
        super().__init__()
        n_in = cfg.latent_dim + cfg.goal_dim + cfg.plan_dim
        self.net = nn.Sequential(
            _mlp([n_in] + [cfg.critic_hidden] * cfg.critic_layers, nn.ELU, layer_norm=True),
            nn.Linear(cfg.critic_hidden, 1),
        )

    def forward(self, latent: Tensor, goal: Tensor, plan: Tensor) -> Tensor:  # -> (B,)
        return self.net(torch.cat([latent, goal, plan], dim=-1)).squeeze(-1)


class ClipProjection(nn.Module):
    """``proj_vis_lang``: seq_feat -> hidden -> proj and goal -> hidden -> proj, plus logit scale."""

    def __init__(self, cfg: ACConfig) -> None:
        super().__init__()
        self.vis = nn.Sequential(
            nn.Linear(cfg.seq_feat_dim, cfg.proj_hidden), nn.ReLU(), nn.Linear(cfg.proj_hidden, cfg.proj_dim)
        )
        self.lang = nn.Sequential(
            nn.Linear(cfg.goal_dim, cfg.proj_hidden), nn.ReLU(), nn.Linear(cfg.proj_hidden, cfg.proj_dim)
        )
        self.logit_scale = nn.Parameter(torch.tensor(float(cfg.clip_logit_init)))

    def forward(self, seq_feat: Tensor, goal: Tensor) -> tuple[Tensor, Tensor]:
        return self.vis(seq_feat), self.lang(goal)


def step_features(steps: Tensor) -> Tensor:
    """(B,) steps since the episode's start -> (B, 2): a linear and a log scale, both O(1) at 20 steps."""
    t = steps.float().unsqueeze(-1)
    return torch.cat([t / 16.0, torch.log1p(t) / 3.0], dim=-1)


class StopHead(nn.Module):
    """p(the ground truth has stopped) from the state's code, goal, plan and the step count."""

    def __init__(self, cfg: ACConfig) -> None:
        super().__init__()
        n_in = cfg.code_dim + cfg.goal_dim + cfg.plan_dim + 2
        self.net = nn.Sequential(
            _mlp([n_in, cfg.stop_hidden, cfg.stop_hidden], nn.ELU), nn.Linear(cfg.stop_hidden, 1)
        )

    def forward(self, code: Tensor, goal: Tensor, plan: Tensor, steps: Tensor) -> Tensor:  # -> (B,) logits
        return self.net(torch.cat([code, goal, plan, step_features(steps)], dim=-1)).squeeze(-1)
