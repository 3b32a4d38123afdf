"""LCVN-AC losses, returns, the tanh-Gaussian density and the stop rule, against independent math."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from torch.distributions import Normal  # noqa: E402

from lcvn_bench.models.ac import losses as L  # noqa: E402
from lcvn_bench.models.ac.agent import is_stop  # noqa: E402
from lcvn_bench.models.ac.config import TINY  # noqa: E402
from lcvn_bench.models.ac.nets import TanhGaussianActor  # noqa: E402


def test_lambda_return_hand_computed() -> None:
    # r = [1, 2, 3], v = [0.5, 1, 2], gamma 0.9, lambda 0.5:
    # R2 = v2 = 2; R1 = 2 + 0.9 (0.5*2 + 0.5*2) = 3.8; R0 = 1 + 0.9 (0.5*1 + 0.5*3.8) = 3.16
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [2.0]])
    out = L.lambda_return(r, v, gamma=0.9, lambda_=0.5)
    assert out.shape == (3, 1)
    # float32 against decimal values: 6 roundings of values ~3 at most; rtol 1e-6 is 8 eps
    np.testing.assert_allclose(out[:, 0].numpy(), [3.16, 3.8, 2.0], rtol=1e-6)


def test_lambda_return_limits() -> None:
    g = torch.Generator().manual_seed(0)
    r, v = torch.rand(5, 4, generator=g), torch.rand(5, 4, generator=g)
    gamma = 0.8
    # lambda = 1: the discounted sum of rewards bootstrapped by the last value
    mc = L.lambda_return(r, v, gamma=gamma, lambda_=1.0)
    for t in range(4):
        want = sum(gamma ** (j - t) * r[j] for j in range(t, 4)) + gamma ** (4 - t) * v[4]
        torch.testing.assert_close(mc[t], want)
    # lambda = 0: one-step TD targets
    td = L.lambda_return(r, v, gamma=gamma, lambda_=0.0)
    torch.testing.assert_close(td[:-1], r[:-1] + gamma * v[1:])


def _max_cos_np(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = []
    for x, y in zip(a, b, strict=False):
        m = max(math.sqrt(float(x @ x)), math.sqrt(float(y @ y)))
        out.append(float(x @ y) / m**2)
    return np.array(out)


def test_max_cos_reward() -> None:
    a = torch.tensor([[1.0, 2.0, 2.0]])
    assert L.max_cos(a, a).item() == pytest.approx(1.0)
    assert L.max_cos(a, 2 * a).item() == pytest.approx(0.5)  # same direction, twice the norm
    assert L.max_cos(a, -a).item() == pytest.approx(-1.0)
    assert L.max_cos(a, torch.tensor([[2.0, -1.0, 0.0]])).item() == pytest.approx(0.0)
    g = torch.Generator().manual_seed(1)
    x, y = torch.randn(16, 32, generator=g), torch.randn(16, 32, generator=g) * 3
    got = L.max_cos(x, y).numpy()
    np.testing.assert_allclose(got, _max_cos_np(x.numpy(), y.numpy()), rtol=1e-5)
    cos = torch.nn.functional.cosine_similarity(x, y).numpy()
    assert (np.abs(got) <= np.abs(cos) + 1e-6).all()  # never above the plain cosine


def _kl_normal_np(m1, s1, m2, s2):  # KL(N1 || N2), elementwise
    return np.log(s2 / s1) + (s1**2 + (m1 - m2) ** 2) / (2 * s2**2) - 0.5


def test_balanced_kl_value_and_gradient_split() -> None:
    g = torch.Generator().manual_seed(2)
    mp, sp = torch.randn(4, 8, generator=g), torch.rand(4, 8, generator=g) + 0.5
    mq, sq = torch.randn(4, 8, generator=g), torch.rand(4, 8, generator=g) + 0.5
    for t in (mp, sp, mq, sq):
        t.requires_grad_(True)
    post, prior = Normal(mp, sp), Normal(mq, sq)
    kl = L.kl_balanced(post, prior, balance=0.8)
    want = _kl_normal_np(*(t.detach().numpy() for t in (mp, sp, mq, sq))).mean()
    assert kl.item() == pytest.approx(float(want), rel=1e-5)
    kl.backward()
    g_post, g_prior = mp.grad.clone(), mq.grad.clone()
    # the full KL's gradients, for comparison: the balance sends 0.2 of it to the posterior, 0.8 to the prior
    m1, m2 = mp.detach().requires_grad_(True), mq.detach().requires_grad_(True)
    torch.distributions.kl_divergence(Normal(m1, sp.detach()), Normal(m2, sq.detach())).mean().backward()
    torch.testing.assert_close(g_post, 0.2 * m1.grad)
    torch.testing.assert_close(g_prior, 0.8 * m2.grad)


def _infonce_np(v: np.ndarray, t: np.ndarray, scale: float) -> float:
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    t = t / np.linalg.norm(t, axis=1, keepdims=True)
    logits = scale * v @ t.T

    def ce(z: np.ndarray) -> float:
        z = z - z.max(axis=1, keepdims=True)
        logp = z - np.log(np.exp(z).sum(axis=1, keepdims=True))
        return float(-np.diag(logp).mean())

    return 0.5 * (ce(logits) + ce(logits.T))


def test_infonce_symmetry_and_value() -> None:
    g = torch.Generator().manual_seed(3)
    v, t = torch.randn(6, 5, generator=g), torch.randn(6, 5, generator=g)
    scale = torch.tensor(math.log(1 / 0.07))
    a, b = L.clip_infonce(v, t, scale), L.clip_infonce(t, v, scale)
    assert a.item() == pytest.approx(b.item(), rel=1e-6)  # symmetric in its two inputs
    perm = torch.randperm(6, generator=g)
    assert L.clip_infonce(v[perm], t[perm], scale).item() == pytest.approx(a.item(), rel=1e-5)
    assert a.item() == pytest.approx(_infonce_np(v.numpy(), t.numpy(), 1 / 0.07), rel=1e-5)
    # aligned pairs score far better than mismatched ones
    assert L.clip_infonce(v, v, scale).item() < 0.1 < L.clip_infonce(v, v[perm.roll(1)], scale).item()


def test_tanh_gaussian_log_prob_matches_numerical_density() -> None:
    """exp(log_prob(a)) equals d/da P(A <= a) = d/da Phi((atanh(a/scale) - mu)/sigma), numerically."""
    cfg = TINY.with_sizes(latent_dim=4, text_dim=4).replace(action_dim=3, action_scale=(0.5, 1.0, 2.0))
    actor = TanhGaussianActor(cfg).double()
    mu = torch.tensor([[0.3, -0.4, 0.0]], dtype=torch.float64)
    sigma = torch.tensor([[0.7, 0.9, 1.5]], dtype=torch.float64)
    dist = Normal(mu, sigma)
    scale = np.array(cfg.action_scale)
    for z0 in (-2.0, -0.3, 0.0, 0.9, 2.5):
        z = torch.full((1, 3), z0, dtype=torch.float64)
        got = actor.log_prob(dist, z).item()
        a = np.tanh(z0) * scale
        h = 1e-6 * scale
        cdf = lambda x: Normal(mu, sigma).cdf(torch.atanh(torch.tensor(x / scale)))  # noqa: E731
        dens = ((cdf(a + h) - cdf(a - h)) / torch.tensor(2 * h)).numpy()
        # float64 central difference with h = 1e-6 of the scale: truncation ~h^2 and rounding
        # ~eps64 / h = 2e-10 in each density; 1e-4 leaves the log of the product far inside
        assert got == pytest.approx(float(np.log(dens).sum()), abs=1e-4)
    # stays finite far in the tails, where 1 - tanh(z)^2 underflows in the naive form
    assert torch.isfinite(actor.log_prob(dist, torch.full((1, 3), 30.0, dtype=torch.float64))).all()


def test_bc_in_pretanh_space() -> None:
    scale = torch.tensor([0.5, 1.0])
    gt = torch.tensor([[0.25, -0.5]])
    mean_z = torch.atanh(gt / scale)
    assert L.bc_pretanh(mean_z, gt, scale).item() == pytest.approx(0.0, abs=1e-12)
    assert L.bc_pretanh(mean_z + 1.0, gt, scale).item() == pytest.approx(1.0)
    # a target on the asymptote stays finite
    assert torch.isfinite(L.bc_pretanh(mean_z, torch.tensor([[0.5, 1.0]]), scale))


def test_actor_objectives() -> None:
    lp = torch.tensor([[0.0, 1.0], [2.0, 3.0], [9.0, 9.0]], requires_grad=True)
    ret = torch.tensor([[1.0, 2.0], [3.0, 4.0], [5.0, 5.0]])
    val = torch.tensor([[1.0, 1.0], [1.0, 1.0], [0.0, 0.0]])
    # reinforce: -(lp * R).mean() over the first H-1 steps = -(0 + 2 + 6 + 12) / 4
    assert L.actor_objective("reinforce", lp, ret, val, advantage_scale=0.1).item() == pytest.approx(-5.0)
    # advantage: A = R - V = [0, 1, 2, 3] -> normalised (A - 1.5) / std -> weighted, scaled
    adv = np.array([0.0, 1.0, 2.0, 3.0])
    adv = (adv - adv.mean()) / adv.std(ddof=1)
    want = -(np.array([0.0, 1.0, 2.0, 3.0]) * adv).mean() * 0.1
    got = L.actor_objective("advantage", lp, ret, val, advantage_scale=0.1)
    assert got.item() == pytest.approx(want, rel=1e-6)
    # a constant shift of the returns changes reinforce but not the advantage objective
    assert L.actor_objective("advantage", lp, ret + 7, val, advantage_scale=0.1).item() == pytest.approx(
        want, rel=1e-6
    )
    with pytest.raises(Exception, match="actor objective"):
        L.actor_objective("ppo", lp, ret, val, advantage_scale=0.1)


def test_stop_rule() -> None:
    a = torch.tensor(
        [
            [0.001, -0.002, 0.005],  # all below 0.01: stop
            [0.001, -0.002, 0.02],  # yaw above: go on
            [0.0, 0.0, 0.0],
            [-0.0099, 0.0099, -0.0099],
        ]
    )
    assert is_stop(a, 0.01).tolist() == [True, False, True, True]
    # the fourth entry (dt, constant in the data) does not take part
    assert is_stop(torch.tensor([[0.0, 0.0, 0.0, 0.1]]), 0.01).tolist() == [True]
    assert is_stop(a, 0.001).tolist() == [False, False, True, False]
