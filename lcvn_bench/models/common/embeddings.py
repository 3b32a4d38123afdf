"""Embeddings: the noise-level embedding, RoPE-3D, and the two action encoders.

Module and parameter names follow the release where it has weights (``linear_1``/``linear_2`` of
diffusers' ``TimestepEmbedding``; ``linear_encoder``/``angular_encoder``/``dt_encoder`` of
``MLPConditionEncoder``), so the key map to released checkpoints is a prefix map.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch import nn

ActionEncoding = Literal["released", "paper"]


def timestep_embedding(
    t: torch.Tensor,
    dim: int = 256,
    *,
    flip_sin_to_cos: bool = True,
    downscale_freq_shift: float = 0.0,
    max_period: float = 10000.0,
) -> torch.Tensor:
    """Sinusoidal features of ``t`` (any shape) -> (*t.shape, dim); diffusers' ``get_timestep_embedding``."""
    half = dim // 2
    exponent = -math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device)
    freqs = torch.exp(exponent / (half - downscale_freq_shift))
    args = t.float()[..., None] * freqs
    emb = torch.cat([torch.sin(args), torch.cos(args)], dim=-1)
    if flip_sin_to_cos:
        emb = torch.cat([emb[..., half:], emb[..., :half]], dim=-1)
    if dim % 2:
        emb = nn.functional.pad(emb, (0, 1))
    return emb


class TimestepMLP(nn.Module):
    """Linear(d_in, h) - SiLU - Linear(h, h): diffusers ``TimestepEmbedding`` (same parameter names)."""

    def __init__(self, in_dim: int, hidden: int) -> None:
        super().__init__()
        self.linear_1 = nn.Linear(in_dim, hidden)
        self.act = nn.SiLU()
        self.linear_2 = nn.Linear(hidden, hidden)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear_2(self.act(self.linear_1(x)))


class NoiseLevelEmbedding(nn.Module):
    """Integer noise level k -> (.., hidden): 256 sin-cos features of k itself, then the MLP.

    The release wraps the MLP as ``noise_level_pos_embedding.embedding`` (DFoT's
    ``StochasticTimeEmbedding`` with p = 0, which has no parameters of its own).
    """

    def __init__(self, hidden: int, freq_dim: int = 256) -> None:
        super().__init__()
        self.freq_dim = freq_dim
        self.embedding = TimestepMLP(freq_dim, hidden)

    def forward(self, k: torch.Tensor) -> torch.Tensor:
        return self.embedding(timestep_embedding(k, self.freq_dim))


class ReleasedActionEncoder(nn.Module):
    """The release's ``MLPConditionEncoder``: [dx, dy, dyaw, dt] (.., 4) -> (.., hidden).

    ``MLP(dx, dy) + MLP(dyaw)`` (hidden - dt_dim wide), concatenated with ``SiLU(Linear(dt))``
    (dt_dim), divided by sqrt(hidden) with ``divide`` (the release). No sin-cos features. Xavier
    init, zero biases.
    """

    def __init__(self, hidden: int, dt_dim: int = 8, *, divide: bool = True) -> None:
        super().__init__()
        lin = hidden - dt_dim
        self.hidden = hidden
        self.divisor = math.sqrt(hidden) if divide else 1.0
        self.linear_encoder = nn.Sequential(nn.Linear(2, 2 * lin), nn.SiLU(), nn.Linear(2 * lin, lin))
        self.angular_encoder = nn.Sequential(nn.Linear(1, 2 * lin), nn.SiLU(), nn.Linear(2 * lin, lin))
        self.dt_encoder = nn.Sequential(nn.Linear(1, dt_dim), nn.SiLU())
        layers = (*self.linear_encoder, *self.angular_encoder, *self.dt_encoder)
        for m in (m for m in layers if isinstance(m, nn.Linear)):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)

    def forward(self, a: torch.Tensor) -> torch.Tensor:
        spatial = self.linear_encoder(a[..., :2]) + self.angular_encoder(a[..., 2:3])
        out = torch.cat([spatial, self.dt_encoder(a[..., 3:4])], dim=-1)
        return out / self.divisor


class PaperActionEncoder(nn.Module):
    """The paper's action embedding (NWM's ``ActionEmbedder``): sin-cos per scalar + MLP, summed.

    Each of dx, dy, dyaw, dt gets its own 256-d sinusoidal features and ``TimestepMLP``; the four
    embeddings are added. Init N(0, 0.02) like the noise-level MLP.
    """

    def __init__(self, hidden: int, freq_dim: int = 256) -> None:
        super().__init__()
        self.freq_dim = freq_dim
        self.scalars = nn.ModuleList([TimestepMLP(freq_dim, hidden) for _ in range(4)])
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, std=0.02)
                nn.init.zeros_(m.bias)

    def forward(self, a: torch.Tensor) -> torch.Tensor:
        feats = [mlp(timestep_embedding(a[..., i], self.freq_dim)) for i, mlp in enumerate(self.scalars)]
        return torch.stack(feats).sum(0)


def make_action_encoder(kind: ActionEncoding, hidden: int, *, divide: bool = True) -> nn.Module:
    """The action encoder ``kind``; ``divide`` (released only) keeps the release's 1/sqrt(hidden)."""
    if kind == "released":
        return ReleasedActionEncoder(hidden, divide=divide)
    if kind == "paper":
        return PaperActionEncoder(hidden)
    raise ValueError(f"unknown action encoding {kind!r} (released or paper)")


def rope_axis_dims(head_dim: int) -> tuple[int, int, int]:
    """Feature dims of the (t, h, w) axes of RoPE-3D over a head of ``head_dim`` (the release's split)."""
    if head_dim % 2:
        raise ValueError(f"RoPE-3D needs an even head dim (got {head_dim})")
    pairs = head_dim // 2
    q, r = divmod(pairs, 3)
    dims = (q, q, q) if r == 0 else (q + 1, q, q) if r == 1 else (q, q + 1, q + 1)
    return (2 * dims[0], 2 * dims[1], 2 * dims[2])


def rope_3d_angles(head_dim: int, sizes: tuple[int, int, int], theta: float = 10000.0) -> torch.Tensor:
    """(T*H*W, head_dim) rotation angles of axial RoPE-3D, tokens in (t, h, w) row-major order.

    Per axis of dim d: frequencies ``theta ** (-2i/d)``, each repeated for its interleaved pair
    (``rotary_embedding_torch`` convention, as the release's ``RotaryEmbeddingND``).
    """
    parts = []
    for axis, (d, n) in enumerate(zip(rope_axis_dims(head_dim), sizes, strict=True)):
        freqs = 1.0 / theta ** (torch.arange(0, d, 2)[: d // 2].float() / d)  # (d/2,)
        ang = torch.arange(n, dtype=torch.float32)[:, None] * freqs  # (n, d/2)
        ang = ang.repeat_interleave(2, dim=-1)  # (n, d)
        shape = [1, 1, 1, d]
        shape[axis] = n
        parts.append(ang.reshape(shape).expand(*sizes, d))
    return torch.cat(parts, dim=-1).reshape(-1, head_dim)


def rotate_half(x: torch.Tensor) -> torch.Tensor:
    """(.., d) interleaved pairs (x1, x2) -> (-x2, x1)."""
    x = x.unflatten(-1, (-1, 2))
    x1, x2 = x.unbind(-1)
    return torch.stack((-x2, x1), dim=-1).flatten(-2)


def apply_rope(x: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
    """Rotate ``x`` (B, heads, N, d) by ``angles`` (>= N, d); the first N positions are used."""
    a = angles[: x.shape[-2]].to(x.dtype)
    return x * a.cos() + rotate_half(x) * a.sin()
