"""The released LCVN-Uni objective (``CustomizeSeq2SeqTrainer.compute_loss``), model-agnostic.

    loss = LS-CE_0.1(every label token: action text and image tokens)      "plan" (covers images too)
         + mean over dx, dy, dyaw of CE(logits at that dimension's bin labels)  "bin", unsmoothed
         + lambda * mean_i sum_k p_i(k) D[y_i, k]                          "imagine", lambda = 1

``p_i`` is the softmax over the image-token logits only, ``D`` the pairwise codebook distances:
Euclidean as released (``codebook_sim="mse"`` computes ``pairwise_euclidean_distance``), or squared
as the paper's equation writes (``squared=True``). Logits at position t predict the label at t + 1
(the causal shift), and -100 labels are ignored, as in transformers' ``LabelSmoother``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch.nn import functional as F

IGNORE = -100


def shift(logits: torch.Tensor, labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, L, V), (B, L) -> flattened logits of positions 0..L-2 and labels 1..L-1."""
    return logits[:, :-1].reshape(-1, logits.shape[-1]), labels[:, 1:].reshape(-1)


def label_smoothed_ce(logits: torch.Tensor, labels: torch.Tensor, epsilon: float = 0.1) -> torch.Tensor:
    """transformers' ``LabelSmoother``: (1 - eps) * NLL + eps * mean over the vocabulary of -log p.

    Both terms are averaged over the active (non -100) label positions; inputs are already shifted.
    """
    active = labels != IGNORE
    logp = F.log_softmax(logits[active].float(), dim=-1)
    y = labels[active]
    nll = -logp.gather(-1, y[:, None]).squeeze(-1).mean()
    smooth = -logp.mean(dim=-1).mean()
    return (1.0 - epsilon) * nll + epsilon * smooth


def bin_ce(
    logits: torch.Tensor, labels: torch.Tensor, bin_ids: Sequence[torch.Tensor]
) -> torch.Tensor | None:
    """Mean over the dimensions present of the CE at positions whose label is one of that dim's bins."""
    parts = []
    for ids in bin_ids:
        mask = torch.isin(labels, ids.to(labels.device))
        if bool(mask.any()):
            parts.append(F.cross_entropy(logits[mask].float(), labels[mask]))
    return torch.stack(parts).mean() if parts else None


def codebook_distances(codebook: torch.Tensor, *, squared: bool = False) -> torch.Tensor:
    """(K, K) pairwise distances of the code embeddings, computed in float64 (as the release)."""
    e = codebook.detach().to(torch.float64)
    d2 = (e[:, None, :] - e[None, :, :]).pow(2).sum(-1)
    return (d2 if squared else d2.clamp_min(0).sqrt()).float()


def l_imagine(
    logits: torch.Tensor, labels: torch.Tensor, image_offset: int, distances: torch.Tensor
) -> torch.Tensor | None:
    """Expected codebook distance at the image label positions (None when there is none).

    ``logits`` / ``labels`` are shifted; image ids are ``image_offset .. image_offset + K``.
    """
    k = distances.shape[0]
    mask = (labels >= image_offset) & (labels < image_offset + k)
    if not bool(mask.any()):
        return None
    p = F.softmax(logits[mask][:, image_offset : image_offset + k].float(), dim=-1)
    target = labels[mask] - image_offset
    return (p * distances.to(p.device)[target]).sum(-1).mean()


def uni_loss(
    logits: torch.Tensor,
    labels: torch.Tensor,
    *,
    bin_ids: Sequence[torch.Tensor],
    image_offset: int,
    distances: torch.Tensor,
    smoothing: float = 0.1,
    imagine_weight: float = 1.0,
    shifted: bool = False,
) -> dict[str, torch.Tensor]:
    """The joint loss and its parts: {"loss", "plan", "bin", "imagine"}.

    ``logits`` (B, L, V) and ``labels`` (B, L) as the model sees them, or, with ``shifted``, already
    shifted and flattened (N, V) / (N,) (a model may compute its head at the label positions only:
    every term is averaged over label positions, so the result is the same).
    """
    lg, lb = (logits, labels) if shifted else shift(logits, labels)
    plan = label_smoothed_ce(lg, lb, smoothing)
    zero = plan.new_zeros(())
    b = bin_ce(lg, lb, bin_ids)
    im = l_imagine(lg, lb, image_offset, distances)
    b = zero if b is None else b
    im = zero if im is None else im
    return {
        "loss": plan + b + imagine_weight * im,
        "plan": plan.detach(),
        "bin": b.detach(),
        "imagine": im.detach(),
    }
