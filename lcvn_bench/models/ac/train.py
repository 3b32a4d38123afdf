"""``lcvn-bench train ac --wm RUN``: the agent trained inside a frozen LCVN-WM, by the shared loop.

The WM checkpoint fixes the latent space (its codec), the context size k and the text encoder; the
agent is built to those sizes. Options (``--option KEY=VALUE``): ``wm`` (the WM run / model folder /
Hub id / ``demo``; required), ``use_language`` (false: the no-instruction ablation, for the agent
and the WM), and any ``ACConfig`` field (``actor_objective=reinforce``, ``horizon=8``, ...).

The GT phase takes the first ``gt_phase_fraction`` of the steps (released: 20 of 100 epochs).
One AdamW optimises the agent: the critic's loss reaches only the critic (its inputs are detached),
so the sum of the two losses trains each part as the release's two optimisers do, with one lr.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

from lcvn_bench.errors import UsageError
from lcvn_bench.models.training import TrainConfig, TrainResult, with_overrides

#: Optimisation per preset. tiny: measured on the training-scale demo (docs/models.md, LCVN-AC):
#: 2,000 steps of which the first 80 % are the GT phase (ACConfig TINY), about 2.3 epochs of its
#: windows; 400 steps with 20 % GT phase gave val_seen ATE 1.94 m against 1.57 m. full: the
#: release's actor optimiser (Adam 2e-4, no weight decay, clip 100, no EMA); 100 epochs of its data
#: is ~60k steps of 64.
TRAIN_PRESETS: dict[str, TrainConfig] = {
    "tiny": TrainConfig(
        max_steps=2000,
        batch_size=16,
        lr=1e-3,
        weight_decay=0.0,
        betas=(0.9, 0.999),
        warmup_steps=20,
        grad_clip=10.0,
        ema_decay=0.0,
        checkpoint_every=250,
    ),
    "full": TrainConfig(
        max_steps=60_000,
        batch_size=64,
        lr=2e-4,
        weight_decay=0.0,
        betas=(0.9, 0.999),
        warmup_steps=1,
        grad_clip=100.0,
        ema_decay=0.0,
        checkpoint_every=2000,
        log_every=50,
        threads=0,
    ),
}


def _ac_options(options: dict[str, str]) -> dict[str, Any]:
    """ACConfig fields from KEY=VALUE strings (``action_scale`` as comma-separated floats)."""
    from lcvn_bench.models.ac.config import ACConfig
    from lcvn_bench.predictors.options import parse_config

    known = {f.name for f in fields(ACConfig)} - {"latent_dim", "text_dim"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise UsageError(
            f"unknown LCVN-AC option(s) {', '.join(unknown)}",
            hint=f"options: wm, use_language, {', '.join(sorted(known))}",
        )
    out: dict[str, Any] = {}
    rest = dict(options)
    if "action_scale" in rest:
        out["action_scale"] = tuple(float(v) for v in str(rest.pop("action_scale")).split(",") if v.strip())
    parsed = parse_config(ACConfig, rest, what="ac")
    out.update({k: getattr(parsed, k) for k in rest})
    return out


def action_range(wm_cfg: Any, cfg: Any) -> tuple[float, ...]:
    """action_scale from the WM's training actions: |mean| + action_range_sd x sd for dx, dy, dyaw
    (dt, the fourth entry of a 4-d action, keeps its given scale)."""
    moves = tuple(
        round(abs(m) + cfg.action_range_sd * s, 6)
        for m, s in zip(wm_cfg.action_mean, wm_cfg.action_std, strict=True)
    )
    return moves + tuple(cfg.action_scale[3:])


def build_model(
    preset: str,
    options: dict[str, str],
    *,
    max_steps: int,
    device: str = "cpu",
    trained: dict[str, Any] | None = None,
) -> tuple[Any, Any, dict[str, Any]]:
    """(LCVNAC with its world attached, the world, run info) for ``preset`` and ``options``."""
    from lcvn_bench.models.ac.config import preset as ac_preset
    from lcvn_bench.models.ac.model import LCVNAC
    from lcvn_bench.models.ac.world import load_world
    from lcvn_bench.models.common.text import make_text_encoder
    from lcvn_bench.predictors.options import parse_bool

    opts = dict(options)
    wm_ref = opts.pop("wm", "")
    if not wm_ref:
        raise UsageError(
            "train ac needs the world model it trains in", hint="pass --wm RUN (a run of lcvn-bench train wm)"
        )
    use_language = parse_bool("use_language", opts.pop("use_language", "true"), what="ac")
    base = ac_preset(preset)
    if "action_scale" in opts:  # an explicit scale replaces the preset's range from the WM
        if "action_range_sd" in opts:
            raise UsageError(
                "ac: action_scale and action_range_sd both given",
                hint="give action_scale (the bounds) or action_range_sd (bounds from the WM's actions)",
            )
        opts["action_range_sd"] = "0"
    cfg = base.replace(**_ac_options(opts)) if opts else base
    world, wm_info = load_world(wm_ref, steps=cfg.wm_sampling_steps, device=device)
    wm_cfg = world.wm.config
    if cfg.action_range_sd > 0:
        cfg = cfg.replace(action_scale=action_range(wm_cfg, cfg))
    text_info = {"name": wm_cfg.text_encoder, "dim": wm_cfg.text_dim, "model": wm_cfg.text_model}
    text = make_text_encoder(wm_cfg.text_encoder, wm_cfg.text_dim, wm_cfg.text_model)
    d = 1
    for v in world.latent_shape:
        d *= int(v)
    cfg = cfg.with_sizes(latent_dim=d, text_dim=text.dim)
    config = {
        "ac": cfg.to_dict(),
        "text_encoder": text_info,
        "wm": wm_info,
        "use_language": use_language,
        "gt_phase_steps": round(cfg.gt_phase_fraction * max_steps),
        "trained": trained or {},
    }
    model = LCVNAC(config).attach(world, text)
    return model, world, config


def train(
    dataset: str,
    out: str | Path,
    *,
    preset: str = "tiny",
    split: str = "train",
    options: dict[str, str] | None = None,
    overrides: dict[str, Any] | None = None,
    resume: bool = True,
    push: str | None = None,
) -> TrainResult:
    """Train LCVN-AC ``preset`` inside the WM ``options['wm']`` on ``split`` of ``dataset`` into ``out``."""
    import numpy as np
    import torch

    from lcvn_bench.models import training
    from lcvn_bench.models.ac.data import ACWindows
    from lcvn_bench.models.data import load_windows
    from lcvn_bench.models.wm.train import latent_cache_dir

    if preset not in TRAIN_PRESETS:
        raise UsageError(f"unknown ac preset {preset!r}", hint=f"choose one of {', '.join(TRAIN_PRESETS)}")
    tcfg = with_overrides(TRAIN_PRESETS[preset], **(overrides or {}))
    torch.manual_seed(tcfg.seed)
    trained = {"preset": preset, "dataset": str(dataset), "split": split, "max_steps": tcfg.max_steps}
    model, world, config = build_model(
        preset, dict(options or {}), max_steps=tcfg.max_steps, device=tcfg.device, trained=trained
    )
    if resume:
        training.refuse_other_config(
            out,
            config,  # the checkpoint's config.json is this dict itself (LCVNAC(config))
            what="agent config or world model",
            hint="resume with the same --preset, --wm and --option values, or choose a new --out",
        )
    wm_cfg = world.wm.config
    traj = load_windows(
        dataset,
        split,
        world.codec,
        window=1,
        dt=wm_cfg.dt,
        cache_dir=latent_cache_dir(),  # also for pixels: decoding every JPEG is most of the cost
    )
    if model.use_language:  # embed every instruction once, in batches, before the loop
        model.embed(sorted({v for t in traj.trajectories for v in t.instructions.values()}))
    # the navigation cap of max_steps 0 (ACConfig): the median training trajectory, in steps
    model.step_cap.fill_(int(np.median([len(t.actions) for t in traj.trajectories])))
    # the reward's centre (reward_center): the mean latent over every training frame
    frames = torch.cat([t.latents.flatten(1) for t in traj.trajectories])
    model.agent.latent_mean.copy_(frames.float().mean(0))
    ac = model.ac_config
    data = ACWindows(traj.trajectories, horizon=ac.horizon, action_dim=ac.action_dim, dt=wm_cfg.dt)
    info = {
        "model": "lcvn-wm-ac",
        "preset": preset,
        "dataset": str(dataset),
        "split": split,
        "trajectories": len(traj.trajectories),
        "windows": len(data),
        "skipped": [f"{i}: {r}" for i, r in traj.skipped],
        "parameters": sum(p.numel() for p in model.parameters() if p.requires_grad),
        "wm": config["wm"]["checkpoint"],
        "gt_phase_steps": config["gt_phase_steps"],
        "step_cap": int(model.step_cap),
    }
    result = training.train(model, data, tcfg, out, resume=resume, run_info=info)
    if push:
        from lcvn_bench.models.checkpoint import push_model

        push_model(model, push)
    return result
