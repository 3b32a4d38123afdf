"""The noise schedule of LCVN-WM (DFoT's discrete diffusion): cosine, T = 1000, zero terminal SNR.

Follows the release (``diffusion/noise_schedule.py::cosine_schedule`` + ``make_beta_schedule``):
``abar_k = f(k + 1) / f(0)`` with ``f(t) = cos((t / T + s) / (1 + s) * pi / 2) ** 2``, s = 0.008;
betas ``1 - abar_k / abar_{k-1}`` clipped to [1e-9, 1]; ``abar`` recomputed as the cumulative
product of ``1 - beta`` (float64, stored float32). The last beta rounds to 1, so ``abar_{T-1} = 0``
exactly: zero terminal SNR, the property v-prediction needs at the pure-noise level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

T_DEFAULT = 1000


def cosine_betas(timesteps: int = T_DEFAULT, s: float = 0.008, clip_min: float = 1e-9) -> torch.Tensor:
    """(T,) float64 betas of the cosine schedule, as the release computes them."""
    t = torch.linspace(0, timesteps, timesteps + 1, dtype=torch.float64) / timesteps
    f = torch.cos((t + s) / (1 + s) * math.pi * 0.5) ** 2
    abar = (f / f[0])[1:]  # (T,): abar_k for k = 0 .. T-1
    alphas = torch.cat([abar[:1], abar[1:] / abar[:-1]])
    return torch.clip(1 - alphas, clip_min, 1.0)


@dataclass(frozen=True)
class NoiseSchedule:
    """Per-level tables of the schedule (float32, on CPU; ``to`` moves them).

    Level ``k`` in [0, T-1] is a noise level; level -1 means "clean" (abar = 1), which is how the
    sampler marks context frames and the final DDIM step.
    """

    betas: torch.Tensor  # (T,)
    alphas_cumprod: torch.Tensor  # (T,) abar_k

    @classmethod
    def cosine(cls, timesteps: int = T_DEFAULT) -> NoiseSchedule:
        betas = cosine_betas(timesteps)
        abar = torch.cumprod(1 - betas, dim=0)
        return cls(betas=betas.float(), alphas_cumprod=abar.float())

    @property
    def timesteps(self) -> int:
        return int(self.betas.shape[0])

    def to(self, device: torch.device | str) -> NoiseSchedule:
        return NoiseSchedule(self.betas.to(device), self.alphas_cumprod.to(device))

    def abar(self, k: torch.Tensor) -> torch.Tensor:
        """abar at integer levels ``k`` (any shape); level -1 gives 1 (clean)."""
        table = torch.cat([self.alphas_cumprod.new_ones(1), self.alphas_cumprod.to(k.device)])
        return table[k.long() + 1]

    def snr(self, k: torch.Tensor) -> torch.Tensor:
        """Signal-to-noise ratio abar / (1 - abar) at levels ``k`` (inf at -1, 0 at T-1)."""
        a = self.abar(k)
        return a / (1 - a)


def ddim_noise_levels(steps: int, timesteps: int = T_DEFAULT) -> torch.Tensor:
    """The sampler's levels, high to low: ``linspace(-1, T-1, S+1).long()`` reversed.

    For S = 10, T = 1000: [999, 899, ..., 99, -1]. -1 is the clean end point. This is DFoT's
    ``ddim_idx_to_noise_level`` and equals diffusers' ``timestep_spacing="trailing"`` with
    ``set_alpha_to_one=True``.
    """
    if not 1 <= steps <= timesteps:
        raise ValueError(f"DDIM steps must be in 1..{timesteps} (got {steps})")
    return torch.linspace(-1, timesteps - 1, steps + 1).long().flip(0)
