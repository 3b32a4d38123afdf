"""LCVN-AC agent: what reaches the WM history, the navigation loop's stop rule, GT vs WM phase."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from torch import Tensor  # noqa: E402

from lcvn_bench.models.ac.agent import History, LCVNAgent  # noqa: E402
from lcvn_bench.models.ac.config import TINY  # noqa: E402

D, E, K = 12, 8, 3


class RecordingDynamics:
    """A stand-in WM that records every (history, actions) it is fed and returns fresh latents."""

    context_frames = K

    def __init__(self) -> None:
        self.calls: list[tuple[Tensor, Tensor]] = []
        self.outputs: list[Tensor] = []

    def __call__(self, history: Tensor, actions: Tensor) -> Tensor:
        self.calls.append((history.clone(), actions.clone()))
        out = history[:, -1] * 0.9 + 0.05 * actions[:, -1].sum(-1, keepdim=True) + 100.0 + len(self.calls)
        self.outputs.append(out.clone())
        return out


def _agent(**changes) -> LCVNAgent:
    """A tiny agent with the released stop rule alone (the stop head's tests ask for one)."""
    torch.manual_seed(0)
    return LCVNAgent(TINY.with_sizes(latent_dim=D, text_dim=E).replace(**{"stop_head": False, **changes}))


def _batch(b: int = 4, h: int = 6):
    g = torch.Generator().manual_seed(5)
    latents = torch.randn(b, h, D, generator=g) - 50.0  # far from anything the stand-in WM returns
    actions = torch.rand(b, h, 3, generator=g) * 0.3
    actions[:, -1] = 0.0
    return latents, actions, torch.randn(b, E, generator=g)


def test_no_future_ground_truth_frame_reaches_the_wm_history() -> None:
    agent = _agent()
    latents, actions, text = _batch()
    wm = RecordingDynamics()
    agent.losses(latents, actions, text, dynamics=wm)
    assert len(wm.calls) == latents.shape[1] - 1
    hist0, acts0 = wm.calls[0]
    # t = 0: the initial latent repeated k times, with zero actions before the one just chosen
    assert hist0.shape == (4, K, D)
    for j in range(K):
        torch.testing.assert_close(hist0[:, j], latents[:, 0])
    assert (acts0[:, :-1] == 0).all() and (acts0[:, -1] != 0).any()
    allowed = [latents[:, 0], *wm.outputs]
    for step, (hist, _) in enumerate(wm.calls):
        for j in range(K):
            frame = hist[:, j]
            assert any(torch.equal(frame, a) for a in allowed), f"step {step} slot {j}: not s0 nor imagined"
            for t in range(1, latents.shape[1]):
                assert not torch.equal(frame, latents[:, t]), f"GT frame {t} leaked into step {step}"
        # slot order: the newest slot is the previous imagined latent
        if step > 0:
            torch.testing.assert_close(hist[:, -1], wm.outputs[step - 1])


def test_history_shift_keeps_actions_with_their_frames() -> None:
    s0 = torch.zeros(1, 2)
    h = History(s0, 3, 3)
    a1, a2 = torch.full((1, 3), 1.0), torch.full((1, 3), 2.0)
    ctx, acts = h.query(a1)
    assert acts[0, :, 0].tolist() == [0.0, 0.0, 1.0]
    h.push(a1, torch.ones(1, 2))
    ctx, acts = h.query(a2)
    assert ctx[0, :, 0].tolist() == [0.0, 0.0, 1.0]  # s0, s0, s1
    assert acts[0, :, 0].tolist() == [0.0, 1.0, 2.0]  # a1 left s0 (the last copy), a2 leaves s1


def test_gt_phase_never_calls_the_wm_and_has_no_actor_term() -> None:
    agent = _agent()
    latents, actions, text = _batch()
    out = agent.losses(latents, actions, text, dynamics=None)
    assert out["actor"].item() == 0.0
    assert -1.0 <= out["reward"].item() <= 1.0
    out["loss"].backward()
    assert agent.critic.net[0][0].weight.grad is not None
    assert agent.actor.mean.weight.grad is not None


def test_critic_loss_trains_only_the_critic() -> None:
    agent = _agent()
    latents, actions, text = _batch()
    out = agent.loss_terms(latents, actions, text, dynamics=RecordingDynamics())
    out["critic_graph"].backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in agent.actor_parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in agent.critic_parameters())


def test_target_critic_is_a_hard_copy_every_interval() -> None:
    agent = _agent(target_update_interval=3)
    w = lambda m: m.net[-1].weight.clone()  # noqa: E731
    assert agent.tick() == 0  # step 0 copies
    for step in (1, 2, 3):
        with torch.no_grad():
            for p in agent.critic.parameters():
                p.add_(1.0)
        assert agent.tick() == step
        assert torch.equal(w(agent.critic), w(agent.critic_target)) == (step == 3)
    assert not any(p.requires_grad for p in agent.critic_target.parameters())


class HalvingDynamics:
    context_frames = 2

    def __call__(self, history: Tensor, actions: Tensor) -> Tensor:
        return history[:, -1] * 0.5


def _policy_reads_state(agent: LCVNAgent) -> None:
    """Make the actor's mean action equal to the first three latent entries (a scripted policy)."""
    from torch.distributions import Normal

    def forward(latent: Tensor, goal: Tensor, plan: Tensor) -> Normal:
        return Normal(torch.atanh(latent[:, :3] / agent.actor.scale), torch.full_like(latent[:, :3], 0.1))

    agent.actor.forward = forward  # type: ignore[method-assign]


def test_navigation_stops_by_the_rule_or_at_the_cap() -> None:
    agent = _agent(stop_threshold=0.01)
    _policy_reads_state(agent)
    s0 = torch.zeros(2, D)
    s0[0, :3] = 0.1  # actions 0.1, 0.05, 0.025, 0.0125, then 0.00625 < 0.01: stop after 4 moves
    s0[1, :3] = 0.5  # 0.5 ... 0.0078: stop after 6 moves
    text = torch.zeros(2, E)
    actions, steps, states = agent.navigate(s0, text, HalvingDynamics(), max_steps=20)
    assert steps.tolist() == [4, 6]
    assert actions.shape == (2, 6, 3) and states.shape == (2, 6, D)
    torch.testing.assert_close(actions[0, :4, 0], torch.tensor([0.1, 0.05, 0.025, 0.0125]))
    assert (actions[0, 4:] == 0).all()  # after its stop an episode's actions are zero
    # the cap: a threshold nothing falls under runs to max_steps
    agent.cfg = agent.cfg.replace(stop_threshold=0.0)
    actions, steps, _ = agent.navigate(s0, text, HalvingDynamics(), max_steps=7)
    assert steps.tolist() == [7, 7] and actions.shape[1] == 7


def test_navigation_is_deterministic_by_default_and_seeded_when_sampling() -> None:
    agent = _agent()
    s0, text = torch.randn(3, D), torch.randn(3, E)
    run = lambda **kw: agent.navigate(s0, text, HalvingDynamics(), max_steps=5, **kw)[0]  # noqa: E731
    g = lambda: torch.Generator().manual_seed(7)  # noqa: E731
    torch.testing.assert_close(run(generator=g()), run(generator=g()))
    a, b = run(deterministic=False, generator=g()), run(deterministic=False, generator=g())
    torch.testing.assert_close(a, b)
    assert not torch.equal(run(deterministic=False, generator=torch.Generator().manual_seed(8)), a)


def test_the_wm_phase_reward_compares_latents_centred_on_the_training_mean() -> None:
    """Two frames that share their layout (the mean) and differ elsewhere: uncentred, max-cos is near
    1 whatever differs; centred on the mean (reward_center, the tiny preset) it is the agreement of
    the differences only."""
    agent = _agent(reward_center=True)
    mean = torch.full((D,), 5.0)
    agent.latent_mean.copy_(mean)
    a, b = mean.clone()[None], mean.clone()[None]
    a[0, 0] += 1.0
    b[0, 1] += 1.0
    assert float(agent.reward(a, b)) == pytest.approx(0.0, abs=1e-6)  # orthogonal differences
    assert float(agent.reward(a, a)) == pytest.approx(1.0, abs=1e-6)
    plain = _agent(reward_center=False)
    plain.latent_mean.copy_(mean)
    # uncentred: <a, b> / max(|a|, |b|)^2 = (12 * 25 + 2 * 5) / (12 * 25 + 10 + 1) = 310 / 311
    assert float(plain.reward(a, b)) == pytest.approx(310 / 311, abs=1e-6)


def test_the_stop_head_ends_an_episode_where_it_says_stopped() -> None:
    """p > 0.5 from the head ends the episode even while the actor still moves; the step count it
    sees is the number of moves made so far."""
    agent = _agent(stop_head=True, stop_threshold=0.0)
    _policy_reads_state(agent)
    seen: list[list[int]] = []

    def head(code: Tensor, goal: Tensor, plan: Tensor, steps: Tensor) -> Tensor:
        seen.append(steps.tolist())
        return steps.float() - torch.tensor([2.5, 4.5])  # episode 0 stops at step 3, episode 1 at 5

    agent.stop_head.forward = head  # type: ignore[union-attr, method-assign]
    s0 = torch.full((2, D), 0.5)
    actions, steps, _ = agent.navigate(s0, torch.zeros(2, E), HalvingDynamics(), max_steps=20)
    assert steps.tolist() == [3, 5]
    assert (actions[0, 3:] == 0).all() and (actions[0, :3] != 0).all()
    assert seen[:6] == [[t, t] for t in range(6)]


def test_the_stop_head_is_trained_on_where_the_ground_truth_stops() -> None:
    """Its labels are True from the trajectory's last frame on (ACWindows), its loss is in the
    policy loss, and a batch without the labels is refused by name."""
    from lcvn_bench.models.ac.data import ACWindows
    from lcvn_bench.models.data import Trajectory

    traj = Trajectory(
        id="t", source="recon", latents=torch.zeros(5, 3, 2, 2),
        actions=torch.full((4, 3), 0.2).numpy(), instructions={"concise": "go"},
    )  # fmt: skip
    windows = ACWindows([traj], horizon=4)
    import numpy as np

    item = windows.item(2, np.random.default_rng(0))  # frames 2, 3, 4 (the last), 4 (padding)
    assert item["start"] == 2 and item["stopped"].tolist() == [False, False, True, True]
    assert item["actions"][2:].abs().sum() == 0
    agent = _agent(stop_head=True)
    latents, actions, text = _batch()
    stopped = torch.zeros(4, 6, dtype=torch.bool)
    stopped[:, -1] = True
    terms = agent.losses(latents, actions, text, dynamics=None, starts=torch.arange(4), stopped=stopped)
    assert terms["stop"] > 0
    with pytest.raises(ValueError, match="start steps"):
        agent.losses(latents, actions, text, dynamics=None)
