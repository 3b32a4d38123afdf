"""Diffusion helpers: q_sample, the v-target, fused min-SNR weights, the per-frame DDIM step.

Shapes: ``x`` is (B, T, C, H, W), noise levels ``k`` are (B, T) int64 (one level per frame, the
diffusion-forcing form; -1 = clean). Every function broadcasts ``abar`` per frame.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from lcvn_bench.models.common.schedule import NoiseSchedule


def _per_frame(v: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """(B, T) -> (B, T, 1, 1, ...) to broadcast against ``x``."""
    return v.reshape(*v.shape, *([1] * (x.dim() - v.dim()))).to(x.dtype)


def q_sample(sched: NoiseSchedule, x0: torch.Tensor, k: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """x_k = sqrt(abar) x0 + sqrt(1 - abar) eps, per frame."""
    a = _per_frame(sched.abar(k), x0)
    return a.sqrt() * x0 + (1 - a).sqrt() * noise


def v_target(sched: NoiseSchedule, x0: torch.Tensor, k: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """v = sqrt(abar) eps - sqrt(1 - abar) x0 (Salimans & Ho), per frame."""
    a = _per_frame(sched.abar(k), x0)
    return a.sqrt() * noise - (1 - a).sqrt() * x0


def x0_eps_from_v(
    sched: NoiseSchedule, x_k: torch.Tensor, k: torch.Tensor, v: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(x0, eps) from a v-prediction at levels ``k``."""
    a = _per_frame(sched.abar(k), x_k)
    return a.sqrt() * x_k - (1 - a).sqrt() * v, (1 - a).sqrt() * x_k + a.sqrt() * v


def fused_min_snr_weights(
    sched: NoiseSchedule, k: torch.Tensor, snr_clip: float = 5.0, decay: float = 0.9, causal: bool = False
) -> torch.Tensor:
    """(B, T) loss weights of DFoT's ``fused_min_snr`` for v-prediction.

    Each frame's clipped, normalised SNR is fused with an exponential average of its neighbours'
    (both directions for a non-causal model), so a noisy frame next to clean ones still carries
    weight. Follows ``discrete_diffusion.py::compute_loss_weights``; v-pred weight is
    ``eps_weight * snr / (snr + 1)``. Levels must be in [0, T-1] (training levels).
    """
    snr = sched.snr(k).float()
    norm_clipped = snr.clamp(max=snr_clip) / snr_clip
    norm = snr / snr_clip

    def cum(reverse: bool) -> torch.Tensor:
        s = norm_clipped.flip(1) if reverse else norm_clipped
        out = torch.zeros_like(s)
        for t in range(s.shape[1]):
            out[:, t] = s[:, t] if t == 0 else decay * out[:, t - 1] + (1 - decay) * s[:, t]
        out = F.pad(out[:, :-1], (1, 0), value=0.0)  # shift: a frame sees only its neighbours
        return out.flip(1) if reverse else out

    c = cum(False) if causal else 0.5 * (cum(True) + cum(False))
    clipped_fused = (1 - (1 - c * decay) * (1 - norm_clipped)) * snr_clip
    fused = (1 - (1 - c * decay) * (1 - norm)) * snr_clip
    eps_w = clipped_fused / fused.clamp(min=1e-8)
    return eps_w * fused / (fused + 1)


def ddim_step(
    sched: NoiseSchedule, x_k: torch.Tensor, k: torch.Tensor, k_next: torch.Tensor, v: torch.Tensor
) -> torch.Tensor:
    """One deterministic DDIM step (eta = 0) from levels ``k`` to ``k_next``, per frame.

    Frames whose level does not change (context frames, marked -1 -> -1) are returned unchanged.
    """
    x0, eps = x0_eps_from_v(sched, x_k, k, v)
    a_next = _per_frame(sched.abar(k_next), x_k)
    out = a_next.sqrt() * x0 + (1 - a_next).sqrt() * eps
    same = _per_frame(k == k_next, x_k).bool()
    return torch.where(same, x_k, out)
