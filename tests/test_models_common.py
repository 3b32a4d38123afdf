"""The shared diffusion parts against hand-computed values and against diffusers."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from tolerance import f32

from lcvn_bench.models.common import diffusion as D
from lcvn_bench.models.common.embeddings import (
    apply_rope,
    rope_3d_angles,
    rope_axis_dims,
    timestep_embedding,
)
from lcvn_bench.models.common.schedule import NoiseSchedule, cosine_betas, ddim_noise_levels


def _f(t: float, s: float = 0.008) -> float:
    return math.cos((t + s) / (1 + s) * math.pi / 2) ** 2


def test_cosine_schedule_matches_hand_computed_values() -> None:
    sched = NoiseSchedule.cosine(1000)
    for k in (0, 1, 10, 500, 998):
        want = _f((k + 1) / 1000) / _f(0.0)  # abar_k = f(k+1)/f(0): the release's indexing
        assert sched.alphas_cumprod[k].item() == pytest.approx(want, rel=1e-5, abs=1e-9)
    assert cosine_betas(1000)[0].item() == pytest.approx(1 - _f(0.001) / _f(0.0), rel=1e-9)


def test_zero_terminal_snr() -> None:
    sched = NoiseSchedule.cosine(1000)
    assert sched.alphas_cumprod[-1].item() == 0.0
    assert sched.snr(torch.tensor([999])).item() == 0.0
    assert torch.all(sched.alphas_cumprod[:-1] > 0)
    assert torch.all(torch.diff(sched.alphas_cumprod) < 0)
    assert sched.abar(torch.tensor([-1])).item() == 1.0  # the clean level of the sampler


def test_q_sample_and_v_target_by_hand() -> None:
    sched = NoiseSchedule.cosine(1000)
    x0 = torch.tensor([0.5, -1.0]).view(1, 2, 1, 1, 1)
    eps = torch.tensor([0.25, 2.0]).view(1, 2, 1, 1, 1)
    k = torch.tensor([[100, 999]])
    a = sched.alphas_cumprod[100].item()
    xk = D.q_sample(sched, x0, k, eps).flatten()
    v = D.v_target(sched, x0, k, eps).flatten()
    # float32 against the float64 formula: 2 square roots, 2 products and a sum, each rounded once;
    # rel 1e-6 is 8 float32 eps
    assert xk[0].item() == pytest.approx(math.sqrt(a) * 0.5 + math.sqrt(1 - a) * 0.25, rel=1e-6)
    assert v[0].item() == pytest.approx(math.sqrt(a) * 0.25 - math.sqrt(1 - a) * 0.5, rel=1e-6)
    assert xk[1].item() == pytest.approx(2.0)  # abar = 0: pure noise
    assert v[1].item() == pytest.approx(1.0)  # v = -x0 at zero SNR
    x0_hat, eps_hat = D.x0_eps_from_v(sched, D.q_sample(sched, x0, k, eps), k, D.v_target(sched, x0, k, eps))
    # there and back: ~6 float32 roundings of values <= 2 (8 eps of 2 allowed)
    assert torch.allclose(x0_hat[:, 0], x0[:, 0], rtol=0, atol=f32(2.0, 8))
    assert torch.allclose(eps_hat, eps, rtol=0, atol=f32(2.0, 8))


def test_fused_min_snr_by_hand_for_two_frames() -> None:
    sched = NoiseSchedule.cosine(1000)
    k = torch.tensor([[10, 900]])
    w = D.fused_min_snr_weights(sched, k, snr_clip=5.0, decay=0.9)
    snr = sched.snr(k)[0].double().tolist()
    nc = [min(s, 5.0) / 5 for s in snr]
    n = [s / 5 for s in snr]
    # bidirectional: frame 0 sees frame 1 (reverse pass), frame 1 sees frame 0 (forward pass)
    cum = [0.5 * (nc[1] * 0.1 * 0 + nc[1]), 0.5 * nc[0]]  # cumulative EMA of one neighbour = its value
    for i in range(2):
        cf = (1 - (1 - cum[i] * 0.9) * (1 - nc[i])) * 5
        f = (1 - (1 - cum[i] * 0.9) * (1 - n[i])) * 5
        assert w[0, i].item() == pytest.approx(cf / f * f / (f + 1), rel=1e-5)


def test_ddim_levels_match_dfot() -> None:
    assert ddim_noise_levels(10).tolist() == [999, 899, 799, 699, 599, 499, 399, 299, 199, 99, -1]
    assert ddim_noise_levels(1).tolist() == [999, -1]


def test_per_frame_ddim_equals_diffusers_for_one_noisy_target() -> None:
    diffusers = pytest.importorskip("diffusers")
    sched = NoiseSchedule.cosine(1000)
    ref = diffusers.DDIMScheduler(
        num_train_timesteps=1000,
        trained_betas=cosine_betas(1000).numpy(),
        prediction_type="v_prediction",
        timestep_spacing="trailing",
        clip_sample=False,
        set_alpha_to_one=True,
    )
    steps = 10
    ref.set_timesteps(steps)
    g = torch.Generator().manual_seed(0)
    context = torch.randn(2, 3, 4, 8, 8, generator=g)
    target = torch.randn(2, 4, 8, 8, generator=g)

    def fake_v(x: torch.Tensor, level: int) -> torch.Tensor:  # any deterministic function of (x, k)
        return torch.tanh(x * 0.7 + 0.001 * level) + 0.1 * x.mean()

    x = torch.cat([context, target[:, None]], dim=1)
    levels = ddim_noise_levels(steps)
    assert ref.timesteps.tolist() == levels[:-1].tolist()
    y = target.clone()
    ctx = torch.full((2, 3), -1)
    for cur, nxt in itertools.pairwise(levels):
        k = torch.cat([ctx, cur.expand(2, 1)], dim=1)
        kn = torch.cat([ctx, nxt.expand(2, 1)], dim=1)
        v = torch.zeros_like(x)
        v[:, -1] = fake_v(x[:, -1], int(cur))
        x = D.ddim_step(sched, x, k, kn, v)
        y = ref.step(fake_v(y, int(cur)), int(cur), y).prev_sample
    assert torch.equal(x[:, :3], context)  # context frames are never updated
    # 10 DDIM steps, each ~6 float32 roundings in ours and in diffusers' order, of values ~4
    # (randn): 10 * 6 * 2 roundings of 4 at most, 2.3e-5 (measured well below 1e-5)
    assert (x[:, -1] - y).abs().max().item() < f32(4.0, 10 * 6 * 2)


def test_timestep_embedding_equals_diffusers() -> None:
    emb = pytest.importorskip("diffusers.models.embeddings")
    t = torch.tensor([0, 1, 17, 999])
    ref = emb.get_timestep_embedding(t, 256, flip_sin_to_cos=True, downscale_freq_shift=0)
    # the same float32 operations (frequencies, products, sin/cos) as diffusers, so equal up to a
    # rounding of the frequency table (8 eps of values <= 1)
    assert torch.allclose(timestep_embedding(t, 256), ref, rtol=0, atol=f32(1.0, 8))


def test_rope_3d_split_and_properties() -> None:
    assert rope_axis_dims(72) == (24, 24, 24)  # XL: 36 pairs, 12/12/12 over (t, h, w)
    assert rope_axis_dims(16) == (4, 6, 6)  # 8 pairs: h and w get the extra ones (release)
    angles = rope_3d_angles(24, (3, 4, 4))
    assert angles.shape == (48, 24)
    assert torch.all(angles[0] == 0)  # position (0, 0, 0) is the identity
    g = torch.Generator().manual_seed(1)
    q = torch.randn(1, 1, 48, 24, generator=g)
    kk = torch.randn(1, 1, 48, 24, generator=g)
    rq = apply_rope(q, angles)
    # rotations keep the norm: 24 terms, each rotated (4 roundings) and squared, summed: 32 eps of the
    # largest norm
    norm = q.norm(dim=-1)
    assert torch.allclose(rq.norm(dim=-1), norm, rtol=0, atol=f32(float(norm.max()), 32))

    # relative: <R(p) q, R(p') k> depends only on p - p'. Shift every position by one frame.
    def tok(t: int, h: int, w: int) -> int:
        return (t * 4 + h) * 4 + w

    a, b = tok(0, 1, 2), tok(1, 3, 0)
    a2, b2 = tok(1, 1, 2), tok(2, 3, 0)
    qa = q[0, 0, a]
    kb = kk[0, 0, b]
    one = torch.stack([qa, qa])[None, None]
    two = torch.stack([kb, kb])[None, None]
    d1 = (apply_rope(one, angles[[a, a2]]) * apply_rope(two, angles[[b, b2]])).sum(-1)
    # two 24-term dot products of rotated vectors (|q||k| ~ 24): 32 eps of that scale
    assert d1[0, 0, 0].item() == pytest.approx(d1[0, 0, 1].item(), abs=f32(float(qa.norm() * kb.norm()), 32))
    # and it does depend on the offset
    d_other = (apply_rope(one, angles[[a, a]]) * apply_rope(two, angles[[b, a]])).sum(-1)
    assert abs(d_other[0, 0, 0].item() - d_other[0, 0, 1].item()) > 1e-4
    assert not torch.allclose(rq, q)


def test_hashing_text_encoder_is_deterministic_and_word_based() -> None:
    from lcvn_bench.models.common.text import HashingTextEncoder

    enc = HashingTextEncoder(32)
    e = enc.encode(["turn left at the door", "Turn LEFT at the door", "go right"])
    assert e.shape == (3, 32)
    assert torch.allclose(e[0], e[1])
    assert not torch.allclose(e[0], e[2])
    assert torch.allclose(e.norm(dim=1), torch.ones(3), rtol=0, atol=f32(1.0, 8))  # 32 squares, one sqrt


def test_pixel_codec_round_trip() -> None:
    from lcvn_bench.models.common.latent import PixelCodec

    rng = np.random.default_rng(0)
    frames = np.repeat(np.repeat(rng.integers(0, 256, (2, 8, 8, 3)), 32, axis=1), 32, axis=2).astype(np.uint8)
    codec = PixelCodec(size=32, unshuffle=2)
    z = codec.encode(frames)
    assert z.shape == (2, 12, 16, 16) == (2, *codec.latent_shape)
    assert z.min() >= -1 and z.max() <= 1
    out = codec.decode(z)
    assert out.shape == (2, 256, 256, 3) and out.dtype == np.uint8
    # 32 px blocks survive the 32 px latent (up to resampling ringing at block edges)
    assert np.abs(out[:, 16::32, 16::32].astype(int) - frames[:, 16::32, 16::32]).max() <= 12


@pytest.mark.models
def test_autoencoderkl_codec_shapes_and_standardisation() -> None:
    diffusers = pytest.importorskip("diffusers")
    from lcvn_bench.models.common.latent import RELEASED_LATENT_MEAN, AutoencoderKLCodec

    torch.manual_seed(0)
    vae = diffusers.AutoencoderKL(
        block_out_channels=(8, 8, 8, 8),
        down_block_types=("DownEncoderBlock2D",) * 4,
        up_block_types=("UpDecoderBlock2D",) * 4,
        latent_channels=4,
        norm_num_groups=4,
        layers_per_block=1,
    )
    codec = AutoencoderKLCodec(vae)
    frames = np.random.default_rng(0).integers(0, 256, (1, 120, 160, 3)).astype(np.uint8)
    z = codec.encode(frames)
    assert z.shape == (1, 4, 32, 32) == (1, *codec.latent_shape)
    raw = vae.encode(torch.zeros(1, 3, 256, 256)).latent_dist.mode()
    assert raw.shape == (1, 4, 32, 32)
    assert codec.decode(z).shape == (1, 256, 256, 3)
    zero = torch.zeros(1, 4, 32, 32)
    back = (zero * codec.std + codec.mean)[0, :, 0, 0]
    assert back.tolist() == pytest.approx(list(RELEASED_LATENT_MEAN))
