"""LDiT: the language-conditioned DiT backbone of LCVN-WM (DFoT's DiT3D + LCVN's cross-attention blocks).

Shapes: latents ``x`` (B, T, C, H, W); per-frame conditioning ``c`` (B, T, D) (noise level +
action); text context ``text`` (B, 1, D) or None; P = (H / p) * (W / p) tokens per frame,
N = T * P tokens in one joint space-time self-attention (``variant: full``, non-causal).

AdaLN is computed **per frame** (``c`` is (B, T, D)) and broadcast over the frame's P tokens. The
release computes it per token from ``c`` repeated P times; the two are identical
(``tests/test_models_wm.py`` computes the release's form beside this one) and per frame is P times
cheaper.

Residual form (``residual``): ``released`` reproduces DFoT's blocks, where the MHSA and FFN
sub-layers *replace* the residual stream by its modulated norm (``x, g = adaLN(x, c); x = x + g *
f(x)``) while cross-attention uses the standard form; ``standard`` is DiT's ``x = x + g *
f(modulate(norm(x)))`` everywhere. Released weights need ``released``.

Parameter names follow the release (``patch_embedder.proj``, ``noise_level_pos_embedding.embedding``,
``blocks.<i>.norm1.modulation.1``, ``attn.qkv``, ``ca.kv``, ``mlp.fc1``, ``final_layer.linear``, ...),
so ``keymap.py`` maps checkpoints by prefix only.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from lcvn_bench.models.common.embeddings import NoiseLevelEmbedding, apply_rope, rope_3d_angles

Residual = Literal["released", "standard"]


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale) + shift


class AdaLayerNormZero(nn.Module):
    """LayerNorm (no affine) modulated by (shift, scale) and a gate from SiLU -> Linear(D, 3D), zero-init."""

    def __init__(self, hidden: int) -> None:
        super().__init__()
        out = nn.Linear(hidden, 3 * hidden)
        nn.init.zeros_(out.weight)
        nn.init.zeros_(out.bias)
        self.modulation = nn.Sequential(nn.SiLU(), out)
        self.norm = nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, N, D) tokens of T frames, c (B, T, D) -> (modulated norm of x, gate), both (B, N, D)."""
        b, n, d = x.shape
        t = c.shape[1]
        shift, scale, gate = self.modulation(c)[:, :, None].chunk(3, dim=-1)  # (B, T, 1, D) each
        h = modulate(self.norm(x.view(b, t, n // t, d)), shift, scale)  # (B, T, P, D)
        return h.reshape(b, n, d), gate.expand(b, t, n // t, d).reshape(b, n, d)


class AdaLayerNorm(nn.Module):
    """The final layer's AdaLN: (shift, scale) from SiLU -> Linear(D, 2D), zero-init."""

    def __init__(self, hidden: int) -> None:
        super().__init__()
        out = nn.Linear(hidden, 2 * hidden)
        nn.init.zeros_(out.weight)
        nn.init.zeros_(out.bias)
        self.modulation = nn.Sequential(nn.SiLU(), out)
        self.norm = nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """x (B, N, D) tokens of T frames, c (B, T, D) -> (B, N, D)."""
        b, n, d = x.shape
        t = c.shape[1]
        shift, scale = self.modulation(c)[:, :, None].chunk(2, dim=-1)  # (B, T, 1, D) each
        return modulate(self.norm(x.view(b, t, n // t, d)), shift, scale).reshape(b, n, d)


class Attention(nn.Module):
    """Multi-head self-attention with RoPE-3D on q and k (SDPA; fused/flash where available)."""

    def __init__(self, hidden: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(hidden, 3 * hidden)
        self.proj = nn.Linear(hidden, hidden)

    def forward(self, x: torch.Tensor, rope: torch.Tensor | None) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        if rope is not None:
            q, k = apply_rope(q, rope), apply_rope(k, rope)
        out = F.scaled_dot_product_attention(q, k, v)  # (B, heads, N, d_h)
        return self.proj(out.transpose(1, 2).reshape(b, n, d))


class CrossAttention(nn.Module):
    """Image tokens attend to the text context: q = Linear(x), (k, v) = Linear(text). No RoPE."""

    def __init__(self, hidden: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(hidden, hidden)
        self.kv = nn.Linear(hidden, 2 * hidden)
        self.proj = nn.Linear(hidden, hidden)

    def forward(self, x: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        h = self.heads
        q = self.q(x).view(b, n, h, d // h).transpose(1, 2)
        k, v = self.kv(ctx).view(b, ctx.shape[1], 2, h, d // h).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(q, k, v)
        return self.proj(out.transpose(1, 2).reshape(b, n, d))


class Mlp(nn.Module):
    """fc1 - GELU(tanh) - fc2 (timm's ``Mlp`` names)."""

    def __init__(self, hidden: int, ratio: float) -> None:
        super().__init__()
        self.fc1 = nn.Linear(hidden, int(hidden * ratio))
        self.act = nn.GELU(approximate="tanh")
        self.fc2 = nn.Linear(int(hidden * ratio), hidden)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


def _xavier(m: nn.Module) -> None:
    if isinstance(m, nn.Linear):
        nn.init.xavier_uniform_(m.weight)
        nn.init.zeros_(m.bias)


class DiTBlock(nn.Module):
    """MHSA -> [CA] -> FFN, each AdaLN-Zero gated. With ``cross_attention`` it is the release's LDiTBlock.

    ``residual`` "released": the MHSA and FFN sub-layers add to the stream's *modulated norm* h
    (DFoT's quirk), "standard": to the stream x (DiT's). Cross-attention is standard in both."""

    def __init__(
        self, hidden: int, heads: int, mlp_ratio: float, *, cross_attention: bool, residual: Residual
    ) -> None:
        super().__init__()
        self.residual = residual
        self.norm1 = AdaLayerNormZero(hidden)
        self.attn = Attention(hidden, heads)
        self.cross_attention = cross_attention
        if cross_attention:
            self.norm_ca = AdaLayerNormZero(hidden)
            self.ca = CrossAttention(hidden, heads)
        self.norm2 = AdaLayerNormZero(hidden)
        self.mlp = Mlp(hidden, mlp_ratio)
        self.attn.apply(_xavier)
        self.mlp.apply(_xavier)
        if cross_attention:
            self.ca.apply(_xavier)

    def forward(
        self,
        x: torch.Tensor,
        c: torch.Tensor,
        rope: torch.Tensor | None,
        text: torch.Tensor | None = None,
        text_mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """x (B, N, D) tokens, c (B, T, D) per-frame conditioning, text (B, L, D) or None,
        text_mask (B,) 0 where a sample has no instruction -> (B, N, D)."""
        released = self.residual == "released"
        h, gate = self.norm1(x, c)  # (B, N, D) each
        x = (h if released else x) + gate * self.attn(h, rope)  # space-time self-attention
        if self.cross_attention and text is not None:
            h, gate = self.norm_ca(x, c)
            out = gate * self.ca(h, text)  # (B, N, D): image tokens attend to the instruction
            if text_mask is not None:  # samples without an instruction skip cross-attention
                out = out * text_mask.view(-1, 1, 1).to(out.dtype)
            x = x + out
        h, gate = self.norm2(x, c)
        return (h if released else x) + gate * self.mlp(h)  # pointwise FFN


class FinalLayer(nn.Module):
    def __init__(self, hidden: int, out_dim: int) -> None:
        super().__init__()
        self.norm_final = AdaLayerNorm(hidden)
        self.linear = nn.Linear(hidden, out_dim)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        return self.linear(self.norm_final(x, c))


class PatchEmbed(nn.Module):
    """Conv2d(C, D, p, stride p): (B*T, C, H, W) -> (B*T, P, D) (timm's ``PatchEmbed`` names)."""

    def __init__(self, channels: int, hidden: int, patch: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(channels, hidden, patch, stride=patch)
        w = self.proj.weight.data
        nn.init.xavier_uniform_(w.view(w.shape[0], -1))
        nn.init.zeros_(self.proj.bias)  # type: ignore[arg-type]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


class LDiT(nn.Module):
    """The backbone: patchify -> blocks (CA at ``language_layers``) -> final layer -> unpatchify."""

    def __init__(
        self,
        *,
        channels: int,
        size: int,
        patch: int,
        frames: int,
        hidden: int,
        depth: int,
        heads: int,
        mlp_ratio: float = 4.0,
        language_layers: tuple[int, ...] = (),
        residual: Residual = "released",
    ) -> None:
        super().__init__()
        if size % patch or hidden % heads:
            raise ValueError(
                f"size {size} must be a multiple of patch {patch}, hidden {hidden} of heads {heads}"
            )
        self.channels, self.size, self.patch, self.frames = channels, size, patch, frames
        self.grid = size // patch
        self.patch_embedder = PatchEmbed(channels, hidden, patch)
        self.noise_level_pos_embedding = NoiseLevelEmbedding(hidden)
        for m in self.noise_level_pos_embedding.modules():
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, std=0.02)
                nn.init.zeros_(m.bias)
        self.blocks = nn.ModuleList(
            DiTBlock(hidden, heads, mlp_ratio, cross_attention=i in language_layers, residual=residual)
            for i in range(depth)
        )
        self.final_layer = FinalLayer(hidden, patch * patch * channels)
        angles = rope_3d_angles(hidden // heads, (frames, self.grid, self.grid))
        self.register_buffer("rope", angles, persistent=False)  # (frames * P, d_head), derived: not saved

    def forward(
        self,
        x: torch.Tensor,
        k: torch.Tensor,
        cond: torch.Tensor | None = None,
        text: torch.Tensor | None = None,
        text_mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """x (B, T, C, H, W), noise levels k (B, T) in [0, T-1], cond (B, T, D) -> v-prediction like x."""
        b, t = x.shape[:2]
        if t > self.frames:
            raise ValueError(f"{t} frames, the model was built for at most {self.frames}")
        tokens = self.patch_embedder(x.flatten(0, 1)).unflatten(0, (b, t)).flatten(1, 2)  # (B, T*P, D)
        c = self.noise_level_pos_embedding(k)  # (B, T, D)
        if cond is not None:
            c = c + cond
        for block in self.blocks:
            tokens = block(tokens, c, self.rope, text, text_mask)
        out = self.final_layer(tokens, c)  # (B, T*P, p*p*C)
        g, p, ch = self.grid, self.patch, self.channels
        out = out.view(b, t, g, g, p, p, ch)  # "(h w) (p q c) -> (h p) (w q) c", as the release
        return out.permute(0, 1, 6, 2, 4, 3, 5).reshape(b, t, ch, g * p, g * p)
