"""LCVN-AC losses and returns (lcvn-ac ``utils/rl_utils.py`` and ``LUMOS.loss``), time-major (H, B).

- ``lambda_return``: the Dreamer recursion bootstrapped from the target critic,
  R_{H-1} = v_{H-1}, R_t = r_t + gamma ((1 - lambda) v_{t+1} + lambda R_{t+1}).
- ``max_cos``: the paper's intrinsic reward <a, b> / max(|a|, |b|)^2.
- ``kl_balanced``: Dreamer-v2 KL balancing between the expert (posterior) and learner (prior) plans.
- ``clip_infonce``: the symmetric CLIP loss between window features and instruction goals.
- ``bc_pretanh``: behaviour cloning on the actor mean in pre-tanh space.
- ``actor_objective``: ``reinforce`` (released: -log pi(a) R on raw returns) or ``advantage``
  (-log pi(a) A with A = R - V normalised over the batch, scaled).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor
from torch.distributions import Normal, kl_divergence

from lcvn_bench.errors import ConfigError


def lambda_return(rewards: Tensor, values: Tensor, *, gamma: float, lambda_: float) -> Tensor:
    """lambda-returns (H, B) from rewards (H, B) and (target) values (H, B).

    As ``rl_utils.lambda_return``: the last return is the bootstrap value itself and the last reward
    is not used (the rollout's last reward is 0 by construction).
    """
    if rewards.shape != values.shape:
        raise ValueError(f"rewards {tuple(rewards.shape)} and values {tuple(values.shape)} differ")
    out = [values[-1]]
    for t in range(rewards.shape[0] - 2, -1, -1):
        out.append(rewards[t] + gamma * ((1.0 - lambda_) * values[t + 1] + lambda_ * out[-1]))
    return torch.stack(out[::-1])


def max_cos(pred: Tensor, target: Tensor) -> Tensor:
    """<pred, target> / max(|pred|, |target|)^2 over the last dim: 1 only when the two are equal."""
    n = torch.maximum(pred.norm(dim=-1), target.norm(dim=-1))
    return (pred * target).sum(dim=-1) / n.square().clamp_min(1e-12)


def _detached(d: Normal) -> Normal:
    return Normal(d.loc.detach(), d.scale.detach())


def kl_balanced(posterior: Normal, prior: Normal, *, balance: float) -> Tensor:
    """balance KL(sg(post) || prior) + (1 - balance) KL(post || sg(prior)), mean over batch and dims.

    The value equals KL(post || prior); the balance only splits the gradient: with 0.8 the prior
    (learner) moves towards the posterior (expert) four times faster than the other way round.
    """
    lhs = kl_divergence(_detached(posterior), prior).mean()
    rhs = kl_divergence(posterior, _detached(prior)).mean()
    return balance * lhs + (1.0 - balance) * rhs


def clip_infonce(vis: Tensor, lang: Tensor, logit_scale: Tensor) -> Tensor:
    """Symmetric InfoNCE over a batch of paired (B, d) features: row i of each is a positive pair."""
    v = vis / vis.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    t = lang / lang.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    logits = logit_scale.exp() * v @ t.t()
    labels = torch.arange(logits.shape[0], device=logits.device)
    return 0.5 * (F.cross_entropy(logits, labels) + F.cross_entropy(logits.t(), labels))


def bc_pretanh(mean_z: Tensor, gt_actions: Tensor, scale: Tensor) -> Tensor:
    """MSE between the actor mean (pre-tanh) and atanh(a_gt / scale), clamped off the asymptotes."""
    target = torch.atanh((gt_actions / scale).clamp(-0.9999, 0.9999))
    return F.mse_loss(mean_z, target)


def actor_objective(
    kind: str, log_probs: Tensor, returns: Tensor, values: Tensor, *, advantage_scale: float
) -> Tensor:
    """The policy-gradient term over the first H-1 steps (the last step has no reward).

    ``reinforce``: -(log pi(a_t) * sg(R_t)).mean(), the released loss (no baseline).
    ``advantage``: -(log pi(a_t) * sg(A_t)).mean() * advantage_scale with A = R - V normalised to
    zero mean and unit std over the batch (models.md section 2.2: the stable variant at tiny scale).
    """
    lp, r = log_probs[:-1], returns[:-1].detach()
    if kind == "reinforce":
        return -(lp * r).mean()
    if kind == "advantage":
        adv = r - values[:-1].detach()
        adv = (adv - adv.mean()) / (adv.std() + 1e-8) if adv.numel() > 1 else adv - adv.mean()
        return -(lp * adv).mean() * advantage_scale
    raise ConfigError(f"unknown actor objective {kind!r}", hint="choose reinforce or advantage")


def critic_loss(values: Tensor, returns: Tensor) -> Tensor:
    """0.5 MSE(v_t, sg(R_t)) over the first H-1 steps (the last return is the bootstrap itself)."""
    return 0.5 * F.mse_loss(values[:-1], returns[:-1].detach())
