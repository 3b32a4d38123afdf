"""Does a world model (and an agent inside it) use its action and its instruction?

Inputs are changed one at a time against a fixed reference, with the same noise in every row
unless the row changes the noise seed. ``benchmarks/conditioning_probe.py`` prints these numbers
for any checkpoint; tests/test_models_probe.py holds the bundled ones to the targets below.

World model (one-step windows of the split: k GT context latents, the next latent; the query's
form: the target's action given, the context's unknown; ``every`` frames apart):

- next-frame MSE (against the GT next latent) with the GT action, zero action (a stop), the actions
  of other windows (a fixed shuffle), and copy-last (the newest context latent); the target is
  GT < 0.8 x zero and GT < shuffled;
- response (MSE against the GT-action sample) to a 0.6 rad turn added to the action, a 1 m longer
  step, the noise seed, a blank instruction and another trajectory's instruction. A model that uses
  its action moves more for the turn than for the seed.

Agent (navigating from each trajectory's start frame with its instruction, deterministic actions):
the mean endpoint shift when the instruction is swapped for another trajectory's and when the seed
(plan draw, WM noise) changes; its stop rate, mean steps and mean action; and the WM-phase reward
(max-cos of the imagined next latent against the GT one) with the GT action against a zero and a
turned action, which is what the WM phase can teach.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

TURN_RAD = 0.6


def windows(data: Any, k: int, every: int) -> dict[str, Any]:
    """One-step windows: context (N, k, C, h, w), next (N, C, h, w), action (N, 3), instruction, traj."""
    ctx, nxt, act, text, owner = [], [], [], [], []
    for n, t in enumerate(data.trajectories):
        instruction = next((v for v in t.instructions.values() if v), "")
        for i in range(k - 1, len(t.actions), every):
            ctx.append(t.latents[i - k + 1 : i + 1])
            nxt.append(t.latents[i + 1])
            act.append(t.actions[i])
            text.append(instruction)
            owner.append(n)
    return {
        "context": torch.stack(ctx).float(),
        "next": torch.stack(nxt).float(),
        "action": torch.from_numpy(np.stack(act)).float(),
        "instruction": text,
        "owner": np.asarray(owner),
    }


def query(actions: torch.Tensor, k: int, dt: float) -> torch.Tensor:
    """(N, k + 1, 4) conditions of a one-step query: context rows unknown (zero), the target's given."""
    cond = torch.zeros(len(actions), k + 1, 4)
    cond[:, -1, :3] = actions
    cond[:, -1, 3] = dt
    return cond


def other(owner: np.ndarray, seed: int = 0) -> np.ndarray:
    """A fixed permutation that sends every window to one of another trajectory (where it can)."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(owner))
    for _ in range(10):
        same = np.flatnonzero(owner[perm] == owner)
        if not len(same):
            break
        perm[same] = perm[rng.permutation(same)] if len(same) > 1 else perm[(same + 1) % len(owner)]
    return perm


def wm_probe(wm: Any, data: Any, *, every: int, steps: int) -> dict[str, float]:
    k, dt = wm.config.context, wm.config.dt
    w = windows(data, k, every)
    ctx, nxt, act = w["context"], w["next"], w["action"]
    perm = other(w["owner"])

    def sample(a: torch.Tensor, texts: list[str], seed: int = 0) -> torch.Tensor:
        out = []
        for lo in range(0, len(ctx), 256):  # batches: the noise of window i depends only on (seed, i)
            g = torch.Generator().manual_seed(seed * 1_000_003 + lo)
            sl = slice(lo, lo + 256)
            out.append(wm.sample_next(ctx[sl], query(a[sl], k, dt), texts[sl], steps=steps, generator=g))
        return torch.cat(out)

    def mse(a: torch.Tensor, b: torch.Tensor) -> float:
        return float(((a - b) ** 2).mean())

    texts = w["instruction"]
    ref = sample(act, texts)
    turned = act.clone()
    turned[:, 2] += TURN_RAD
    longer = act.clone()
    longer[:, 0] += 1.0
    rows = {
        "windows": float(len(ctx)),
        "mse_gt_action": mse(ref, nxt),
        "mse_zero_action": mse(sample(torch.zeros_like(act), texts), nxt),
        "mse_shuffled_action": mse(sample(act[perm], texts), nxt),
        "mse_copy_last": mse(ctx[:, -1], nxt),
        "response_turn_0.6rad": mse(sample(turned, texts), ref),
        "response_1m_forward": mse(sample(longer, texts), ref),
        "response_noise_seed": mse(sample(act, texts, seed=1), ref),
    }
    if wm.config.use_language:
        rows["response_blank_instruction"] = mse(sample(act, [""] * len(texts)), ref)
        rows["response_other_instruction"] = mse(sample(act, [texts[i] for i in perm]), ref)
    rows["ratio_gt_to_zero"] = rows["mse_gt_action"] / rows["mse_zero_action"]
    rows["ratio_turn_to_seed"] = rows["response_turn_0.6rad"] / rows["response_noise_seed"]
    return rows


def rollout_probe(wm: Any, data: Any, *, horizon: int, steps: int) -> dict[str, float]:
    """Latent MSE at step 1 and step ``horizon`` of an autoregressive rollout driven by the GT actions
    (the protocol's rollout: the GT context's own actions unknown, an imagined frame's known),
    against copy-last (the newest GT context latent held)."""
    k, dt = wm.config.context, wm.config.dt
    ctx, fut, acts, texts = [], [], [], []
    for t in data.trajectories:
        instruction = next((v for v in t.instructions.values() if v), "")
        for i in range(k - 1, len(t.actions) - horizon + 1, horizon):
            ctx.append(t.latents[i - k + 1 : i + 1])
            fut.append(t.latents[i + 1 : i + 1 + horizon])
            acts.append(torch.from_numpy(np.asarray(t.actions[i : i + horizon])))
            texts.append(instruction)
    if not ctx:
        return {}
    window, future, a = torch.stack(ctx).float(), torch.stack(fut).float(), torch.stack(acts).float()
    n = len(window)
    known = torch.zeros(n, k, 4)  # conditions of the window's frames (unknown for the GT context)
    g = torch.Generator().manual_seed(0)
    outs = []
    for j in range(horizon):
        target = torch.zeros(n, 1, 4)
        target[:, 0, :3], target[:, 0, 3] = a[:, j], dt
        cond = torch.cat([known, target], dim=1)
        nxt = wm.sample_next(window, cond, texts, steps=steps, generator=g)
        outs.append(nxt)
        window = torch.cat([window[:, 1:], nxt[:, None]], dim=1)
        known = torch.cat([known[:, 1:], target], dim=1)
    pred = torch.stack(outs, 1)
    last = torch.stack(ctx).float()[:, -1:]
    err = ((pred - future) ** 2).mean(dim=(0, 2, 3, 4))
    copy = ((last - future) ** 2).mean(dim=(0, 2, 3, 4))
    return {
        "rollout_windows": float(n),
        "rollout_mse_at_1": float(err[0]),
        f"rollout_mse_at_{horizon}": float(err[-1]),
        "copy_last_mse_at_1": float(copy[0]),
        f"copy_last_mse_at_{horizon}": float(copy[-1]),
    }


def ac_probe(model: Any, data: Any, *, steps: int) -> dict[str, float]:
    from lcvn_bench import geometry
    from lcvn_bench.scoring.navigation import navigation_metrics

    trajs = [t for t in data.trajectories if any(t.instructions.values())]
    s0 = torch.stack([t.latents[0] for t in trajs]).float().flatten(1)
    texts = [next(v for v in t.instructions.values() if v) for t in trajs]
    perm = other(np.arange(len(trajs)))
    world = model.world

    def endpoints(instr: list[str], seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
        g = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            acts, n, _ = model.agent.navigate(
                s0,
                model.embed(instr),
                world.dynamics(model.wm_instructions(instr), g),
                deterministic=True,
                max_steps=model.max_steps(),
                generator=g,
            )
        ends, paths = [], []
        for i in range(len(trajs)):
            path = acts[i, : int(n[i]), :3].double().numpy()
            xy, _ = geometry.integrate_actions(path)
            ends.append(xy[-1])
            paths.append(path)
        return np.stack(ends), n.numpy(), acts[..., :3].reshape(-1, 3).numpy(), paths

    def ate(paths: list[np.ndarray]) -> float:  # the protocol's ATE (hold) against each GT path
        gt = [np.asarray(t.actions[:, :3], dtype=np.float64) for t in trajs]
        return float(navigation_metrics(paths, gt, np.ones(len(gt))).ate_m.mean())

    ref, n_ref, a_ref, p_ref = endpoints(texts, 0)
    swap, _, _, p_swap = endpoints([texts[i] for i in perm], 0)
    _, _, _, p_blank = endpoints([""] * len(texts), 0)
    seed, _, _, _ = endpoints(texts, 1)
    cap = model.max_steps()
    gt_steps = np.array([len(t.actions) for t in trajs])
    # the WM-phase reward of one step from each trajectory's first frames, GT vs other actions
    k = world.context_frames
    first = [t for t in trajs if len(t.actions) >= 1]
    hist = torch.stack([t.latents[0] for t in first]).float().flatten(1)[:, None].repeat(1, k, 1)
    gt_next = torch.stack([t.latents[1] for t in first]).float().flatten(1)
    gt_a = torch.from_numpy(np.stack([t.actions[0] for t in first])).float()
    rewards = {}
    for name, a in (
        ("gt", gt_a),
        ("zero", torch.zeros_like(gt_a)),
        ("turn", gt_a + torch.tensor([0, 0, TURN_RAD])),
    ):
        acts = torch.zeros(len(first), k, model.ac_config.action_dim)
        acts[:, -1, :3] = a
        g = torch.Generator().manual_seed(0)
        dyn = world.dynamics(model.wm_instructions([texts[trajs.index(t)] for t in first]), g)
        with torch.no_grad():
            rewards[name] = float(model.agent.reward(dyn(hist, acts), gt_next).mean())
    return {
        "episodes": float(len(trajs)),
        "endpoint_shift_instruction_swap_m": float(np.linalg.norm(swap - ref, axis=1).mean()),
        "endpoint_shift_seed_m": float(np.linalg.norm(seed - ref, axis=1).mean()),
        "ate_m_own_instruction": ate(p_ref),
        "ate_m_swapped_instruction": ate(p_swap),
        "ate_m_blank_instruction": ate(p_blank),
        # how far the stop is from the GT's, in steps, against stopping at the cap
        "steps_abs_error": float(np.abs(n_ref - gt_steps).mean()),
        "steps_abs_error_at_cap": float(np.abs(cap - gt_steps).mean()),
        "stop_rate": float((n_ref < cap).mean()),
        "mean_steps": float(n_ref.mean()),
        "mean_dx": float(a_ref[:, 0].mean()),
        "mean_dy": float(a_ref[:, 1].mean()),
        "mean_dyaw": float(a_ref[:, 2].mean()),
        "reward_gt_action": rewards["gt"],
        "reward_zero_action": rewards["zero"],
        "reward_turned_action": rewards["turn"],
        "step_cap": float(cap),
        "ddim_steps": float(steps),
    }


def probe(
    dataset: str,
    split: str = "val_seen",
    *,
    wm: str = "demo",
    ac: str = "demo",
    every: int = 2,
    ddim: int = 0,
    rollout: int = 8,
) -> dict[str, Any]:
    """Every probe of ``wm`` (and ``ac``; "" skips either) on ``split`` of an exported dataset."""
    from lcvn_bench.models.ac.world import load_world
    from lcvn_bench.models.data import load_windows
    from lcvn_bench.models.wm.train import latent_cache_dir

    out: dict[str, Any] = {"dataset": dataset, "split": split}
    if wm:
        world, info = load_world(wm)
        model = world.wm
        data = load_windows(dataset, split, world.codec, window=1, cache_dir=latent_cache_dir())
        steps = ddim or model.config.ddim_steps
        out["wm"] = {
            "checkpoint": info["checkpoint"],
            "ddim_steps": steps,
            **wm_probe(model, data, every=every, steps=steps),
            **(rollout_probe(model, data, horizon=rollout, steps=steps) if rollout else {}),
        }
    if ac:
        from lcvn_bench.models.ac.model import load_agent

        agent, info = load_agent(ac, ddim_steps=ddim)
        codec = agent.world.codec  # type: ignore[attr-defined]  # the WM world the agent was trained in
        data = load_windows(dataset, split, codec, window=1, cache_dir=latent_cache_dir())
        out["ac"] = {"checkpoint": info["checkpoint"], **ac_probe(agent, data, steps=info["ddim_steps"])}
    return out
