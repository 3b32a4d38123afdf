"""The tiny preset's causal transformer (pre-norm, learned positions, SDPA attention, KV cache).

Its attention projections are named ``q_proj``, ``k_proj``, ``v_proj``, ``o_proj`` and its head
``lm_head``, the names of Chameleon's, so the released ``LoraConfig`` (target_modules q/k/v/o,
modules_to_save lm_head) applies to it unchanged through ``peft``.

``forward(ids, cache)`` returns the logits and the updated cache: one ``(k, v)`` pair per layer, each
(B, heads, length, head_dim). Feeding a sequence in pieces with the cache gives the same logits as
feeding it at once (tested).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

Cache = list[tuple[torch.Tensor, torch.Tensor]]


@dataclass(frozen=True)
class TinyLMConfig:
    vocab_size: int
    d_model: int = 128
    n_layers: int = 4
    n_heads: int = 4
    d_ff: int = 512
    max_len: int = 512
    dropout: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class Attention(nn.Module):
    def __init__(self, c: TinyLMConfig) -> None:
        super().__init__()
        self.n_heads = c.n_heads
        self.head_dim = c.d_model // c.n_heads
        self.q_proj = nn.Linear(c.d_model, c.d_model, bias=False)
        self.k_proj = nn.Linear(c.d_model, c.d_model, bias=False)
        self.v_proj = nn.Linear(c.d_model, c.d_model, bias=False)
        self.o_proj = nn.Linear(c.d_model, c.d_model, bias=False)
        self.dropout = c.dropout

    def _heads(self, x: torch.Tensor) -> torch.Tensor:
        b, t, _ = x.shape
        return x.view(b, t, self.n_heads, self.head_dim).transpose(1, 2)

    def forward(
        self,
        x: torch.Tensor,
        past: tuple[torch.Tensor, torch.Tensor] | None,
        pad: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        q, k, v = self._heads(self.q_proj(x)), self._heads(self.k_proj(x)), self._heads(self.v_proj(x))
        n_past = 0
        if past is not None:
            n_past = past[0].shape[2]
            k = torch.cat([past[0], k], dim=2)
            v = torch.cat([past[1], v], dim=2)
        tq, tk = q.shape[2], k.shape[2]
        p = self.dropout if self.training else 0.0
        if pad is not None:  # left padding: row b's first pad[b] keys are padding (see TinyCausalLM)
            qi = torch.arange(n_past, n_past + tq, device=x.device)[:, None]
            kj = torch.arange(tk, device=x.device)[None, :]
            ok = (kj <= qi)[None] & (kj[None] >= pad[:, None, None])
            ok = ok | (kj == qi)[None]  # a padding query sees itself (its output is never used)
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=ok[:, None], dropout_p=p)
        elif n_past == 0:
            y = F.scaled_dot_product_attention(q, k, v, is_causal=True, dropout_p=p)
        elif tq == 1:
            y = F.scaled_dot_product_attention(q, k, v, dropout_p=p)
        else:  # a chunk after a cached prefix: query i sees keys 0 .. n_past + i
            allowed = torch.ones(tq, tk, dtype=torch.bool, device=x.device).tril(diagonal=n_past)
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=allowed, dropout_p=p)
        b = x.shape[0]
        return self.o_proj(y.transpose(1, 2).reshape(b, tq, -1)), (k, v)


class Block(nn.Module):
    def __init__(self, c: TinyLMConfig) -> None:
        super().__init__()
        self.input_layernorm = nn.LayerNorm(c.d_model)
        self.self_attn = Attention(c)
        self.post_attention_layernorm = nn.LayerNorm(c.d_model)
        self.mlp = nn.Sequential(nn.Linear(c.d_model, c.d_ff), nn.GELU(), nn.Linear(c.d_ff, c.d_model))
        self.drop = nn.Dropout(c.dropout)

    def forward(
        self,
        x: torch.Tensor,
        past: tuple[torch.Tensor, torch.Tensor] | None,
        pad: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        a, kv = self.self_attn(self.input_layernorm(x), past, pad)
        x = x + self.drop(a)
        x = x + self.drop(self.mlp(self.post_attention_layernorm(x)))
        return x, kv


class TinyCausalLM(nn.Module):
    """A small decoder-only transformer over the ``UniVocab`` id space."""

    def __init__(self, config: TinyLMConfig) -> None:
        super().__init__()
        if config.d_model % config.n_heads:
            raise ValueError(f"d_model {config.d_model} is not divisible by n_heads {config.n_heads}")
        self.config = config
        self.embed_tokens = nn.Embedding(config.vocab_size, config.d_model)
        self.embed_positions = nn.Embedding(config.max_len, config.d_model)
        self.layers = nn.ModuleList([Block(config) for _ in range(config.n_layers)])
        self.norm = nn.LayerNorm(config.d_model)
        self.lm_head = nn.Linear(config.d_model, config.vocab_size, bias=False)
        self.apply(self._init)

    @staticmethod
    def _init(m: nn.Module) -> None:
        if isinstance(m, (nn.Linear, nn.Embedding)):
            nn.init.normal_(m.weight, std=0.02)
            if isinstance(m, nn.Linear) and m.bias is not None:
                nn.init.zeros_(m.bias)

    def hidden(
        self, input_ids: torch.Tensor, cache: Cache | None = None, pad: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, Cache]:
        """The final normed hidden states (B, T, d) and the cache; ``lm_head`` of them is the logits.

        ``pad`` (B,): row b is left-padded by pad[b] tokens (batched decoding of prompts of several
        lengths): its positions count from its first real token and its padding is never attended.
        """
        n_past = cache[0][0].shape[2] if cache else 0
        t = input_ids.shape[1]
        if n_past + t > self.config.max_len:
            raise ValueError(f"sequence of {n_past + t} tokens exceeds max_len {self.config.max_len}")
        pos = torch.arange(n_past, n_past + t, device=input_ids.device)[None]
        if pad is not None:
            pos = (pos - pad[:, None]).clamp_min(0)
        x = self.embed_tokens(input_ids) + self.embed_positions(pos)
        new: Cache = []
        for i, layer in enumerate(self.layers):
            x, kv = layer(x, cache[i] if cache else None, pad)
            new.append(kv)
        return self.norm(x), new

    def forward(
        self, input_ids: torch.Tensor, cache: Cache | None = None, pad: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, Cache]:
        h, new = self.hidden(input_ids, cache, pad)
        return self.lm_head(h), new
