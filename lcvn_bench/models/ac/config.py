"""LCVN-AC presets: network sizes, the rollout, the loss weights and the stop rule.

``full`` is the released agent (lcvn-ac ``config/behavior_model/**``, ``train_dfot.yaml``; the sizes
are the ones ``setup_input_sizes`` forces for a 4x32x32 WM latent). ``tiny`` is the CPU preset the
demo and the tests train in minutes. Two sizes are not fixed by a preset but by the world model and
the text encoder the agent is trained against: ``latent_dim`` (the flattened WM latent, 4096 for the
released VAE) and ``text_dim`` (the pooled instruction embedding, 512 for CLIP ViT-B/32). They are
filled in when the agent is built (``ACConfig.with_sizes``) and saved with the checkpoint.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from lcvn_bench.errors import ConfigError

ACTOR_OBJECTIVES = ("reinforce", "advantage")


@dataclass(frozen=True)
class ACConfig:
    # -- sizes fixed by the world model / text encoder (0 = not yet known)
    latent_dim: int = 0  # flattened WM latent C*h*w (released: 4*32*32 = 4096)
    text_dim: int = 0  # pooled instruction embedding (released: CLIP ViT-B/32, 512)
    # -- networks (lcvn-ac behavior_model/*.yaml)
    code_hidden: int = 1024  # CodeNetwork 4096 -> 1024 -> code_dim, LayerNorm
    code_dim: int = 128
    goal_hidden: int = 2048  # language goal 512 -> 2048 -> 2048 -> goal_dim, LayerNorm
    goal_layers: int = 2
    goal_dim: int = 32
    plan_dim: int = 256
    recognition_layers: int = 2  # plan recognition: nn.TransformerEncoder over the window's codes
    recognition_heads: int = 8
    recognition_ff: int = 2048
    recognition_dropout: float = 0.1
    recognition_max_len: int = 10  # learned positions
    seq_feat_dim: int = 4096  # Linear(code_dim, seq_feat_dim), mean over time ("seq_feat")
    proposal_hidden: int = 2048  # plan proposal [code(s0); goal] -> 4 x (Linear, ReLU) -> 2*plan_dim
    proposal_layers: int = 4
    actor_hidden: int = 256  # GaussianDecoder: 8 x (Linear, LayerNorm(eps 1e-3), ELU)
    actor_layers: int = 8
    critic_hidden: int = 1024  # critic: 8 x (Linear, LayerNorm, ELU) -> 1
    critic_layers: int = 8
    proj_hidden: int = 128  # CLIP-style projections seq_feat -> 128 -> 64, goal -> 128 -> 64
    proj_dim: int = 64
    # -- actions: [dx, dy, dyaw] (+ dt when action_dim is 4; the released agent keeps dt = 0.1)
    action_dim: int = 4
    action_scale: tuple[float, ...] = (0.5, 0.5, 0.5, 0.5)  # a = tanh(z) * scale
    # > 0: ``train ac`` sets action_scale of [dx, dy, dyaw] to |mean| + action_range_sd x sd of the
    # world model's training actions (its config's action_mean / action_std), so the agent acts
    # within the range the WM has seen (unbounded, the tiny agent learnt to send a WM that reads
    # its action sideways steps of 19 sd: docs/models.md, LCVN-AC). 0: action_scale as given
    action_range_sd: float = 0.0
    dt_s: float = 0.1  # the dt the released data carries; used only when action_dim == 4
    log_std_min: float = -5.0
    log_std_max: float = 2.0
    # -- rollout and returns
    horizon: int = 10  # H = seq_len
    gamma: float = 0.995
    lambda_: float = 0.95
    target_update_interval: int = 100  # hard copy of the critic into the target critic (steps)
    # -- loss weights (loss/default.yaml)
    # "advantage" (normalised R - V) is the default: the released "reinforce" (raw returns, no
    # baseline) diverged in the measured tiny runs (docs/models.md, LCVN-AC)
    actor_objective: str = "advantage"
    actor_alpha: float = 1.0
    advantage_scale: float = 0.1  # weight of the normalised-advantage objective
    bc_alpha: float = 0.2
    kl_beta: float = 0.1
    kl_balance: float = 0.8  # 0.8 KL(sg(post)||prior) + 0.2 KL(post||sg(prior))
    clip_beta: float = 3.0
    clip_logit_init: float = math.log(1 / 0.07)
    # -- the WM-phase reward max_cos(s_hat, s^E) on flattened latents. reward_center: both latents
    # minus the training split's mean latent first (``LCVNAgent.latent_mean``, recorded by the
    # trainer). Uncentred, two demo frames share their layout (sky, floor, walls) and every action
    # scored max-cos 0.99 +- 0.001; centred, the score is the agreement of what differs between
    # frames (docs/models.md, conditioning probe). The release does not centre.
    reward_center: bool = False
    # -- schedule: the GT phase (next states from the data, reward = action agreement) comes first
    gt_phase_fraction: float = 0.2  # released: 20 of 100 epochs
    wm_sampling_steps: int = 10  # DDIM steps of the frozen WM inside the rollout (released ckpt: 10)
    # -- optimisers (actor Adam 2e-4; critic AdamW 3e-4, eps 1e-5, wd 0.01; clip 100 for both)
    actor_lr: float = 2e-4
    critic_lr: float = 3e-4
    critic_weight_decay: float = 0.01
    grad_clip: float = 100.0
    # -- inference: stop when every |a_i| (dt excluded) is below the threshold, or at the step cap.
    # max_steps 0: the cap is the median step count of the trajectories the agent was trained on
    # (``LCVNAC.step_cap``, recorded by the trainer), a training statistic like the straight
    # baseline's length
    stop_threshold: float = 0.01
    max_steps: int = 64
    # -- a learned stop (not in the release): a head p(stopped | state, goal, plan, steps since the
    # start) trained by binary cross-entropy on where the ground truth stops, in both phases; the
    # episode also ends where it says p > 0.5. The released rule alone needs |a| < threshold, which
    # a mean-regressing actor reaches only where stopping is certain from the view: on the demo's
    # 16x16 latents it never was (stop rate 0, docs/models.md, LCVN-AC)
    stop_head: bool = False
    stop_hidden: int = 64
    stop_beta: float = 1.0  # weight of the stop head's cross-entropy

    def __post_init__(self) -> None:
        if self.actor_objective not in ACTOR_OBJECTIVES:
            raise ConfigError(
                f"actor_objective must be one of {', '.join(ACTOR_OBJECTIVES)} (got {self.actor_objective!r})"
            )
        if self.action_dim not in (3, 4):
            raise ConfigError(f"action_dim must be 3 ([dx, dy, dyaw]) or 4 (+ dt) (got {self.action_dim})")
        if self.action_range_sd < 0:
            raise ConfigError(f"action_range_sd must be >= 0 (got {self.action_range_sd})")
        if len(self.action_scale) != self.action_dim:
            raise ConfigError(
                f"action_scale has {len(self.action_scale)} entries for action_dim {self.action_dim}"
            )
        if self.horizon < 2 or self.horizon > self.recognition_max_len:
            raise ConfigError(
                f"horizon must be in 2..recognition_max_len={self.recognition_max_len} (got {self.horizon})"
            )
        if not 0.0 <= self.gt_phase_fraction <= 1.0:
            raise ConfigError(f"gt_phase_fraction must be in [0, 1] (got {self.gt_phase_fraction})")
        if self.code_dim % self.recognition_heads:
            raise ConfigError(
                f"code_dim {self.code_dim} is not divisible by recognition_heads {self.recognition_heads}"
            )

    def with_sizes(self, *, latent_dim: int, text_dim: int) -> ACConfig:
        return dataclasses.replace(self, latent_dim=int(latent_dim), text_dim=int(text_dim))

    def replace(self, **changes: Any) -> ACConfig:
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ConfigError(
                f"unknown LCVN-AC option(s) {', '.join(unknown)}", hint=f"options: {sorted(known)}"
            )
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["action_scale"] = list(self.action_scale)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ACConfig:
        d = dict(d)
        if "action_scale" in d:
            d["action_scale"] = tuple(float(x) for x in d["action_scale"])
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"LCVN-AC config has unknown key(s) {', '.join(unknown)}")
        return cls(**d)


#: The released agent's sizes and weights (models.md section 2.1 / 2.2); the actor objective is the
#: stable ``advantage`` (``actor_objective=reinforce`` for the release's).
FULL = ACConfig()

#: CPU preset (models.md section 4.3 AC-TINY): code 32, goal 16, plan 16, actor/critic 2 x 64,
#: a 1-layer transformer of width 32, H = 6. Actions are [dx, dy, dyaw] (the benchmark has no dt).
#: The tanh bounds come from the WM's training actions (action_range_sd 4: on the training-scale
#: demo dx 0.907 m, dy 0.064 m, dyaw 0.476 rad); action_scale 1.0 is used only without that range.
TINY = ACConfig(
    code_hidden=64,
    code_dim=32,
    goal_hidden=64,
    goal_layers=2,
    goal_dim=16,
    plan_dim=16,
    recognition_layers=1,
    recognition_heads=4,
    recognition_ff=64,
    recognition_dropout=0.0,
    recognition_max_len=10,
    seq_feat_dim=64,
    proposal_hidden=64,
    proposal_layers=2,
    actor_hidden=64,
    actor_layers=2,
    critic_hidden=64,
    critic_layers=2,
    proj_hidden=32,
    proj_dim=16,
    action_dim=3,
    action_scale=(1.0, 1.0, 1.0),
    action_range_sd=4.0,
    horizon=6,
    target_update_interval=20,
    # the tiny WM's own sampler: one DDIM step, its mean (its 10-step sample predicts worse,
    # docs/models.md, LCVN-WM results)
    wm_sampling_steps=1,
    # a GT-phase step costs ~0.03 s on CPU, a WM-phase step ~0.5 s with 4 DDIM steps per imagined
    # latent: with 2,000 steps, 80 % GT phase buys 1,600 behaviour-cloning steps for the price of
    # ~50 WM-phase steps and keeps 400 steps inside the WM (docs/models.md, LCVN-AC)
    gt_phase_fraction=0.8,
    actor_lr=1e-3,
    critic_lr=1e-3,
    grad_clip=10.0,
    # the demo's smallest mean step is GO Stanford's 0.12 m: 0.05 m is "not moving" at every source
    stop_threshold=0.05,
    reward_center=True,
    # the tiny actor does not learn the released stop rule on the demo (its mean action at the
    # trajectories' last frames stays ~0.25 m, teacher-forced on GT latents; docs/models.md, LCVN-AC):
    # the stop head decides, and the cap is the training trajectories' median length, not 48 steps
    stop_head=True,
    max_steps=0,
)

PRESETS: dict[str, ACConfig] = {"tiny": TINY, "full": FULL}


def preset(name: str) -> ACConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown LCVN-AC preset {name!r}", hint=f"choose one of {', '.join(PRESETS)}")
    return PRESETS[name]
