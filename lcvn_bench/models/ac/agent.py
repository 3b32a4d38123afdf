"""The LCVN-AC agent: training rollouts (GT phase, WM phase) and the open-loop navigation loop.

The agent works on flattened WM latents (B, D). The world model reaches it through one callable,
``Dynamics``: ``(history (B, k, D), actions (B, k, A)) -> next latent (B, D)``, bound to the
batch's instructions,
where ``actions[:, j]`` is the action taken from history frame j (the last one is the action just
chosen). ``lcvn_bench.models.ac.world`` adapts LCVN-WM to it; tests pass a recording stand-in.

The WM history is built only from the window's first latent and what the WM itself imagined: at
t = 0 it is s_0 repeated k times with zero actions (the paper's padding); it never holds a later
ground-truth frame (the release warm-starts it with GT frames f0..f3, models.md section 0 item 9).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lcvn_bench.models.ac import losses as L
from lcvn_bench.models.ac.config import ACConfig
from lcvn_bench.models.ac.nets import (
    ClipProjection,
    CodeEncoder,
    Critic,
    LanguageGoal,
    PlanProposal,
    PlanRecognition,
    StopHead,
    TanhGaussianActor,
)

Dynamics = Callable[[Tensor, Tensor], Tensor]


def is_stop(actions: Tensor, threshold: float) -> Tensor:
    """The stop rule: True where every |a_i| of [dx, dy, dyaw] is below ``threshold`` ((.., A) -> (..)).

    dt (a fourth entry, constant in the data) is not part of the rule: a stop is "no motion".
    """
    return (actions[..., :3].abs() < threshold).all(dim=-1)


class History:
    """The k-frame WM context: s_0 repeated with zero actions at t = 0, shifted by every step.

    ``prev_actions[:, j]`` is the action that left ``latents[:, j]`` (k-1 of them); the action that
    leaves the newest latent is the one being queried.
    """

    def __init__(self, s0: Tensor, k: int, action_dim: int) -> None:
        self.latents = s0.unsqueeze(1).repeat(1, k, 1)  # (B, k, D)
        self.prev_actions = s0.new_zeros(s0.shape[0], k - 1, action_dim)  # (B, k-1, A)

    def query(self, action: Tensor) -> tuple[Tensor, Tensor]:
        """(history (B, k, D), actions (B, k, A)) for the latent that follows ``action``."""
        return self.latents, torch.cat([self.prev_actions, action.unsqueeze(1)], dim=1)

    def push(self, action: Tensor, latent: Tensor) -> None:
        self.prev_actions = torch.cat([self.prev_actions, action.unsqueeze(1)], dim=1)[:, 1:]
        self.latents = torch.cat([self.latents[:, 1:], latent.unsqueeze(1)], dim=1)


@dataclass
class Rollout:
    """Time-major tensors of one training rollout."""

    z: Tensor  # (H, B, A) pre-tanh samples
    actions: Tensor  # (H, B, A)
    means: Tensor  # (H, B, A) pre-tanh means
    log_probs: Tensor  # (H, B)
    values: Tensor  # (H, B)
    target_values: Tensor  # (H, B)
    rewards: Tensor  # (H, B)
    stop_logits: Tensor | None  # (H, B) the stop head's, None without one


class LCVNAgent(nn.Module):
    """Networks of section 2.1 of models.md and the losses of section 2.2."""

    def __init__(self, cfg: ACConfig) -> None:
        super().__init__()
        if cfg.latent_dim <= 0 or cfg.text_dim <= 0:
            raise ValueError("ACConfig.latent_dim and text_dim must be set (ACConfig.with_sizes)")
        self.cfg = cfg
        self.code = CodeEncoder(cfg)
        self.language_goal = LanguageGoal(cfg)
        self.plan_recognition = PlanRecognition(cfg)
        self.plan_proposal = PlanProposal(cfg)
        self.actor = TanhGaussianActor(cfg)
        self.critic = Critic(cfg)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.proj = ClipProjection(cfg)
        self.stop_head = StopHead(cfg) if cfg.stop_head else None
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))  # loss() calls in training
        # the training split's mean latent (flattened), subtracted before the reward under
        # ``reward_center`` (set by the trainer, saved with the weights)
        self.register_buffer("latent_mean", torch.zeros(cfg.latent_dim))

    # ------------------------------------------------------------------ parameters

    def critic_parameters(self) -> list[nn.Parameter]:
        return list(self.critic.parameters())

    def actor_parameters(self) -> list[nn.Parameter]:
        """Every trained parameter that is not the critic's (the release's ``actor_params``)."""
        skip = {id(p) for p in self.critic.parameters()} | {id(p) for p in self.critic_target.parameters()}
        return [p for p in self.parameters() if id(p) not in skip and p.requires_grad]

    def update_target(self) -> None:
        self.critic_target.load_state_dict(self.critic.state_dict())

    # ------------------------------------------------------------------ training

    def rollout(
        self,
        latents: Tensor,
        gt_actions: Tensor,
        goal: Tensor,
        plan: Tensor,
        *,
        dynamics: Dynamics | None,
        starts: Tensor | None = None,
    ) -> Rollout:
        """H steps from latents[:, 0]. ``dynamics`` None is the GT phase: the next state is the data's
        and the reward is cos(a_k, a_gt,k); otherwise the frozen WM imagines the next state (no grad)
        and the reward is max_cos(s_hat_{k+1}, s^E_{k+1}). The last step's reward is 0.
        ``starts`` (B,): the window's first frame counted from its trajectory's start (the stop
        head's step count; required with one)."""
        cfg = self.cfg
        n_b, n_h, _ = latents.shape
        goal_c, plan_c = goal.detach(), plan.detach()  # the critic loss trains the critic only
        state = latents[:, 0]
        history = History(state, self._context_frames(dynamics), cfg.action_dim) if dynamics else None
        out: dict[str, list[Tensor]] = {k: [] for k in ("z", "a", "mean", "lp", "v", "vt", "r", "stop")}
        if self.stop_head is not None and starts is None:
            raise ValueError("an agent with a stop head needs the windows' start steps (starts)")
        for k in range(n_h):
            if self.stop_head is not None:
                assert starts is not None
                out["stop"].append(self.stop_head(self.code(state), goal, plan, starts + k))
            dist = self.actor(state, goal, plan)
            z, a = self.actor.sample(dist)
            if cfg.actor_objective == "advantage":
                lp = self.actor.log_prob(dist, z.detach())  # the score function
            else:
                lp = self.actor.log_prob(dist, z)  # as released: z keeps its reparameterised path
            out["z"].append(z)
            out["a"].append(a)
            out["mean"].append(dist.mean)
            out["lp"].append(lp)
            out["v"].append(self.critic(state.detach(), goal_c, plan_c))
            with torch.no_grad():
                out["vt"].append(self.critic_target(state.detach(), goal_c, plan_c))
            if k == n_h - 1:
                out["r"].append(torch.zeros(n_b, device=latents.device))
                break
            if dynamics is None:
                out["r"].append(F.cosine_similarity(a.detach(), gt_actions[:, k], dim=-1))
                state = latents[:, k + 1]
            else:
                assert history is not None
                with torch.no_grad():
                    ctx, acts = history.query(a.detach())
                    nxt = dynamics(ctx, acts)
                history.push(a.detach(), nxt)
                out["r"].append(self.reward(nxt, latents[:, k + 1]))
                state = nxt
        return Rollout(
            z=torch.stack(out["z"]),
            actions=torch.stack(out["a"]),
            means=torch.stack(out["mean"]),
            log_probs=torch.stack(out["lp"]),
            values=torch.stack(out["v"]),
            target_values=torch.stack(out["vt"]),
            rewards=torch.stack(out["r"]),
            stop_logits=torch.stack(out["stop"]) if out["stop"] else None,
        )

    def reward(self, imagined: Tensor, expert: Tensor) -> Tensor:
        """The WM-phase reward of imagined latents (B, D) against the expert's (B, D)."""
        if self.cfg.reward_center:
            mean: Tensor = self.latent_mean  # type: ignore[assignment]
            return max_cos_reward(imagined - mean, expert - mean)
        return max_cos_reward(imagined, expert)

    @staticmethod
    def _context_frames(dynamics: Dynamics | None) -> int:
        return int(getattr(dynamics, "context_frames", 1))

    def losses(
        self,
        latents: Tensor,
        gt_actions: Tensor,
        text: Tensor,
        *,
        dynamics: Dynamics | None,
        starts: Tensor | None = None,
        stopped: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """``loss`` (minimised) and the logged terms of one batch; see ``loss_terms``."""
        terms = self.loss_terms(latents, gt_actions, text, dynamics=dynamics, starts=starts, stopped=stopped)
        del terms["policy_graph"], terms["critic_graph"]
        return terms

    def loss_terms(
        self,
        latents: Tensor,
        gt_actions: Tensor,
        text: Tensor,
        *,
        dynamics: Dynamics | None,
        starts: Tensor | None = None,
        stopped: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """Every loss of one batch. latents (B, H, D) GT window, gt_actions (B, H, A) whose rows past
        the trajectory's end are 0, text (B, E) instruction embeddings. ``dynamics`` None = GT phase
        (actor_alpha 0, as released). ``loss`` = policy (actor + bc + kl + clip [+ stop]) + critic.
        With a stop head: ``starts`` (B,) the windows' first step, ``stopped`` (B, H) where the
        ground truth has stopped (its last frame and the padding past it)."""
        cfg = self.cfg
        codes = self.code(latents)  # (B, H, code)
        goal = self.language_goal(text)
        posterior, seq_feat = self.plan_recognition(codes)
        prior = self.plan_proposal(codes[:, 0], goal)
        plan = posterior.rsample()  # the rollout plan is the expert's during training (released)
        ro = self.rollout(latents, gt_actions, goal, plan, dynamics=dynamics, starts=starts)
        returns = L.lambda_return(ro.rewards, ro.target_values, gamma=cfg.gamma, lambda_=cfg.lambda_)
        gt_t = gt_actions.transpose(0, 1)  # (H, B, A)
        scale: Tensor = self.actor.scale  # type: ignore[assignment]
        alpha = 0.0 if dynamics is None else cfg.actor_alpha
        actor = alpha * L.actor_objective(
            cfg.actor_objective, ro.log_probs, returns, ro.values, advantage_scale=cfg.advantage_scale
        )
        bc = cfg.bc_alpha * L.bc_pretanh(ro.means[:-1], gt_t[:-1], scale)
        kl = cfg.kl_beta * L.kl_balanced(posterior, prior, balance=cfg.kl_balance)
        vis, lang = self.proj(seq_feat, goal)
        clip = L.clip_infonce(vis, lang, self.proj.logit_scale)
        critic = L.critic_loss(ro.values, returns)
        policy = actor + bc + kl + cfg.clip_beta * clip
        stop = torch.zeros((), device=latents.device)
        if ro.stop_logits is not None:
            if stopped is None:
                raise ValueError("an agent with a stop head needs the windows' stop labels (stopped)")
            stop = F.binary_cross_entropy_with_logits(ro.stop_logits, stopped.transpose(0, 1).float())
            policy = policy + cfg.stop_beta * stop
        with torch.no_grad():
            action_mse = F.mse_loss(ro.actions[:-1, ..., :3], gt_t[:-1, ..., :3])
        terms = {
            "loss": policy + critic,
            "policy_graph": policy,
            "critic_graph": critic,
            "policy": policy.detach(),
            "actor": actor.detach(),
            "bc": bc.detach(),
            "kl": kl.detach(),
            "clip": clip.detach(),
            "critic": critic.detach(),
            "reward": ro.rewards[:-1].mean().detach(),
            "return": returns.mean().detach(),
            "action_mse": action_mse,
        }
        if ro.stop_logits is not None:
            terms["stop"] = stop.detach()
        return terms

    def tick(self) -> int:
        """Called once at the start of every training step (as ``LUMOS.training_step``): hard-copies
        the critic into the target every ``target_update_interval`` steps, step 0 included. Returns
        the step's number (the counter is a buffer, so a resumed run continues it)."""
        updates: Tensor = self.updates  # type: ignore[assignment]
        step = int(updates)
        if step % self.cfg.target_update_interval == 0:
            self.update_target()
        updates.add_(1)
        return step

    # ------------------------------------------------------------------ inference

    @torch.no_grad()
    def navigate(
        self,
        s0: Tensor,
        text: Tensor,
        dynamics: Dynamics,
        *,
        deterministic: bool = True,
        max_steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Open-loop navigation from s0 (B, D): the plan is sampled once from the learner, then actor
        and WM alternate until the stop rule (or, with one, the stop head's p > 0.5) or the step cap.

        Returns actions (B, L, A), the per-episode number of steps before the stop n (B,) (L where
        the cap was reached), and the imagined latents (B, L, D) (entry j follows actions[:, j])."""
        cfg = self.cfg
        cap = int(max_steps or cfg.max_steps)
        if cap <= 0:
            raise ValueError("navigate needs a step cap (max_steps > 0; LCVNAC.max_steps gives the agent's)")
        goal = self.language_goal(text)
        prior = self.plan_proposal(self.code(s0), goal)
        eps = torch.randn(prior.loc.shape, generator=generator, device=s0.device)
        plan = prior.loc + prior.scale * eps
        history = History(s0, self._context_frames(dynamics), cfg.action_dim)
        state = s0
        n_b = s0.shape[0]
        steps = torch.full((n_b,), cap, dtype=torch.long, device=s0.device)
        done = torch.zeros(n_b, dtype=torch.bool, device=s0.device)
        acts, states = [], []
        for t in range(cap):
            dist = self.actor(state, goal, plan)
            head_stop = torch.zeros(n_b, dtype=torch.bool, device=s0.device)
            if self.stop_head is not None:
                t_steps = torch.full((n_b,), t, dtype=torch.long, device=s0.device)
                head_stop = self.stop_head(self.code(state), goal, plan, t_steps) > 0.0  # p > 0.5
            if deterministic:
                z = dist.mean
            else:
                z = dist.mean + dist.stddev * torch.randn(
                    dist.mean.shape, generator=generator, device=s0.device
                )
            a = self.actor.squash(z)
            stop = (is_stop(a, cfg.stop_threshold) | head_stop) & ~done
            steps[stop] = t
            done |= stop
            if bool(done.all()):
                break
            a = torch.where(done.unsqueeze(-1), torch.zeros_like(a), a)
            ctx, hist_acts = history.query(a)
            nxt = dynamics(ctx, hist_acts)
            history.push(a, nxt)
            acts.append(a)
            states.append(nxt)
            state = nxt
        if not acts:
            return (
                s0.new_zeros(n_b, 0, cfg.action_dim),
                steps.clamp(max=0),
                s0.new_zeros(n_b, 0, s0.shape[-1]),
            )
        return torch.stack(acts, 1), steps.clamp(max=len(acts)), torch.stack(states, 1)


def max_cos_reward(pred: Tensor, target: Tensor) -> Tensor:
    """The intrinsic reward of the paper's equation on flattened latents."""
    return L.max_cos(pred.flatten(1), target.flatten(1))
