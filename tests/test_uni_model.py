"""LCVN-Uni's model side: loss, constrained decoding, KV cache, LoRA, the Anole adapter, the VQ."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from tolerance import f32  # noqa: E402

from lcvn_bench.models.uni import losses  # noqa: E402
from lcvn_bench.models.uni.action_tokens import ActionBinTokenizer, BinSpec  # noqa: E402
from lcvn_bench.models.uni.decoding import (  # noqa: E402
    StepGrammar,
    decode_images_forced,
    decode_step,
    decode_steps_batched,
)
from lcvn_bench.models.uni.tiny_lm import TinyCausalLM, TinyLMConfig  # noqa: E402
from lcvn_bench.models.uni.vocab import BOI, EOI, UniVocab  # noqa: E402
from lcvn_bench.models.uni.vq import PatchKMeansVQ  # noqa: E402

pytestmark = pytest.mark.models


# --------------------------------------------------------------------------------------------------
# Loss


def test_l_imagine_against_a_hand_computed_three_code_example() -> None:
    # codes e0=(0,0), e1=(3,4), e2=(6,8): Euclidean distances d01=5, d02=10, d12=5
    codebook = torch.tensor([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]])
    d = losses.codebook_distances(codebook)
    assert torch.allclose(d, torch.tensor([[0.0, 5, 10], [5, 0, 5], [10, 5, 0]]))
    offset = 4  # ids 0..3 are text, 4..6 the image codes
    logits = torch.full((2, 7), 7.0)  # the text logits must not enter the softmax over image ids
    logits[0, 4:] = torch.log(torch.tensor([0.2, 0.3, 0.5]))
    logits[1, 4:] = torch.log(torch.tensor([0.6, 0.2, 0.2]))
    labels = torch.tensor([offset + 1, offset + 0])
    # position 0, target code 1: 0.2*5 + 0.3*0 + 0.5*5 = 3.5; position 1, target 0: 0.2*5 + 0.2*10 = 3.0
    got = losses.l_imagine(logits, labels, offset, d)
    assert got is not None and math.isclose(float(got), (3.5 + 3.0) / 2, rel_tol=1e-6)
    sq = losses.codebook_distances(codebook, squared=True)
    got_sq = losses.l_imagine(logits, labels, offset, sq)  # 0.2*25 + 0.5*25 = 17.5; 0.2*25 + 0.2*100 = 25
    assert got_sq is not None and math.isclose(float(got_sq), (17.5 + 25.0) / 2, rel_tol=1e-6)
    assert losses.l_imagine(logits, torch.tensor([0, 1]), offset, d) is None


def test_label_smoothed_ce_matches_transformers_label_smoother() -> None:
    from transformers.trainer_pt_utils import LabelSmoother

    g = torch.Generator().manual_seed(0)
    logits = torch.randn(3, 9, 20, generator=g)
    labels = torch.randint(0, 20, (3, 9), generator=g)
    labels[:, :4] = -100
    want = LabelSmoother(epsilon=0.1)({"logits": logits}, labels, shift_labels=True)
    lg, lb = losses.shift(logits, labels)
    # a mean of 15 log-softmax sums of 20 terms in float32, ours and transformers' in another
    # order: 20 + 15 roundings of the loss's scale at most
    got = losses.label_smoothed_ce(lg, lb, 0.1)
    assert torch.allclose(got, want, rtol=0, atol=f32(float(want.abs()), 35))


def test_joint_loss_is_plan_plus_bin_plus_imagine() -> None:
    g = torch.Generator().manual_seed(1)
    logits = torch.randn(2, 6, 12, generator=g)
    labels = torch.tensor([[-100, -100, 3, 4, 9, 10], [-100, 5, 3, 8, 11, -100]])
    bin_ids = [torch.tensor([3]), torch.tensor([4, 5]), torch.tensor([6])]  # dx, dy, dyaw (dyaw absent)
    d = losses.codebook_distances(torch.randn(4, 3, generator=g))
    out = losses.uni_loss(logits, labels, bin_ids=bin_ids, image_offset=8, distances=d)
    lg, lb = losses.shift(logits, labels)
    m_dx, m_dy = lb == 3, (lb == 4) | (lb == 5)
    bin_want = (
        torch.nn.functional.cross_entropy(lg[m_dx], lb[m_dx])
        + torch.nn.functional.cross_entropy(lg[m_dy], lb[m_dy])
    ) / 2
    assert torch.allclose(out["bin"], bin_want)
    assert torch.allclose(out["loss"], out["plan"] + out["bin"] + out["imagine"])
    assert float(out["imagine"]) > 0


# --------------------------------------------------------------------------------------------------
# Constrained decoding and the KV cache


def _small_vocab(n_codes: int = 6) -> tuple[UniVocab, ActionBinTokenizer]:
    bins = ActionBinTokenizer(BinSpec((-0.05, 0.03), (-0.02, 0.02), 0.01, 0.01))
    vocab = UniVocab.build(["Move by dx: , dy: , dyaw: Stop go left"], bins.vocabulary, n_codes)
    return vocab, bins


class RandomLogits:
    """A "model" whose logits are fresh random numbers at every position (and a cache it counts)."""

    def __init__(self, vocab_size: int, seed: int, stop_bias: float) -> None:
        self.g = torch.Generator().manual_seed(seed)
        self.vocab_size = vocab_size
        self.stop_bias = stop_bias

    def __call__(self, ids: torch.Tensor, cache: object) -> tuple[torch.Tensor, object]:
        logits = torch.randn(1, ids.shape[1], self.vocab_size, generator=self.g) * 10
        logits[..., 0] += self.stop_bias
        return logits, cache


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), stop_bias=st.floats(-20, 20), temperature=st.sampled_from([0.0, 1.0]))
def test_constrained_decoding_never_emits_an_invalid_token(
    seed: int, stop_bias: float, temperature: float
) -> None:
    vocab, bins = _small_vocab()
    grammar = StepGrammar.for_vocab(vocab, bins, tokens_per_frame=5)
    model = RandomLogits(vocab.size, seed, stop_bias)
    gen = torch.Generator().manual_seed(seed)
    out = decode_step(model, [1, 7, 8], grammar, temperature=temperature, generator=gen)
    if out.stop:
        assert out.ids == [vocab.id_of("Stop")]
        return
    pieces = [vocab.piece(i) for i in out.ids]
    assert pieces[:4] == ["Move", "by", "dx", ":"]
    assert pieces[5:8] == [",", "dy", ":"] and pieces[9:12] == [",", "dyaw", ":"]
    for slot, dim in ((4, "dx"), (8, "dy"), (12, "dyaw")):
        assert pieces[slot] in bins.dim_tokens(dim)
    assert out.ids[13] == BOI and out.ids[-1] == EOI and len(out.ids) == 13 + 1 + 5 + 1
    image = torch.tensor(out.ids[14:-1])
    assert bool(((image >= vocab.image_offset) & (image < vocab.size)).all())
    assert out.codes is not None and out.codes.tolist() == (image - vocab.image_offset).tolist()
    assert bins.decode([vocab.piece(i) for i in out.bin_ids or ()])  # decodes to an action


def _tiny_lm(vocab_size: int, seed: int = 0) -> TinyCausalLM:
    torch.manual_seed(seed)
    lm = TinyCausalLM(
        TinyLMConfig(vocab_size=vocab_size, d_model=32, n_layers=2, n_heads=4, d_ff=64, max_len=96)
    )
    return lm.eval()


def test_kv_cached_forward_equals_the_full_forward() -> None:
    lm = _tiny_lm(50)
    ids = torch.randint(0, 50, (2, 40), generator=torch.Generator().manual_seed(3))
    full, _ = lm(ids)
    a, cache = lm(ids[:, :17])
    b, cache = lm(ids[:, 17:18], cache)
    c, _ = lm(ids[:, 18:], cache)  # a chunk after a cached prefix
    # Attention over a cached prefix sums the same terms in chunks: a few float32 roundings of the
    # logits' scale through 2 layers (measured 1.6 eps of max|logit|; 32 eps allowed).
    tol = f32(float(full.abs().max()), 32)
    assert torch.allclose(torch.cat([a, b, c], dim=1), full, rtol=0, atol=tol)


def test_kv_cached_decoding_equals_uncached_decoding() -> None:
    vocab, bins = _small_vocab()
    grammar = StepGrammar.for_vocab(vocab, bins, tokens_per_frame=5)
    for seed in range(4):
        lm = _tiny_lm(vocab.size, seed)
        prompt = [1, *range(6, 16)]
        cached = decode_step(lm, prompt, grammar, use_cache=True)
        plain = decode_step(lm, prompt, grammar, use_cache=False)
        assert cached.ids == plain.ids
        for x, y in zip(cached.choice_logits, plain.choice_logits, strict=True):
            # as the full forward above: the cache reorders the attention sums (32 eps of the scale)
            assert torch.allclose(x, y, rtol=0, atol=f32(float(y.abs().max()), 32))
        # a shared prefix computed once and reused
        _, prefix_cache = lm(torch.tensor([prompt[:4]]))
        shared = decode_step(lm, prompt[4:], grammar, cache=prefix_cache, prefix_ids=prompt[:4])
        assert shared.ids == plain.ids
        # teacher-forced image decoding: the batched path equals one decode_step per row
        dx, dy, dyaw = (vocab.id_of(t) for t in bins.encode([0.02, -0.01, 0.0]))
        forced_bins = [(dx, dy, dyaw), (dx + 1, dy, dyaw), (dx, dy, dyaw + 2)]
        prompts = [prompt, [*prompt[:-1], 20], prompt]
        rows = [decode_step(lm, p, grammar, forced_bins=f) for p, f in zip(prompts, forced_bins, strict=True)]
        assert all(not r.stop and r.bin_ids == f for r, f in zip(rows, forced_bins, strict=True))
        batch = decode_images_forced(
            lm, [p[4:] for p in prompts], grammar, forced_bins, cache=prefix_cache, prefix_ids=prompt[:4]
        )
        assert batch.tolist() == [r.codes.tolist() for r in rows if r.codes is not None]
        # free decoding of prompts of several lengths in one left-padded batch equals one row at a time
        many = [prompt, prompt[:5], [1, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 14], prompt[3:]]
        together = decode_steps_batched(lm, many, grammar)
        alone = [decode_step(lm, p, grammar) for p in many]
        assert [a.ids for a in together] == [b.ids for b in alone]


# --------------------------------------------------------------------------------------------------
# LoRA through peft


def test_released_lora_config_applies_to_the_tiny_model() -> None:
    from lcvn_bench.models.uni.anole import LORA_PRESETS, apply_lora, trainable_parameters

    lm = _tiny_lm(60)
    d = lm.config.d_model
    n_layers = lm.config.n_layers
    peft_model = apply_lora(lm, "release")
    r = LORA_PRESETS["release"]["r"]
    want = n_layers * 4 * r * (d + d) + lm.lm_head.weight.numel()  # A (r x in) + B (out x r), head copy
    assert trainable_parameters(peft_model) == want
    names = {n for n, p in peft_model.named_parameters() if p.requires_grad}
    assert all("lora_" in n or "lm_head" in n for n in names)
    assert any("o_proj.lora_A" in n for n in names)
    assert not any("embed_tokens" in n or "fc" in n or "mlp" in n for n in names)
    # one optimiser step changes only the adapters and the head
    before = {n: p.detach().clone() for n, p in peft_model.named_parameters()}
    opt = torch.optim.AdamW([p for p in peft_model.parameters() if p.requires_grad], lr=1e-2)
    peft_model.train()
    logits, _ = peft_model(torch.randint(0, 60, (2, 10)))
    logits.square().mean().backward()
    opt.step()
    changed = {n for n, p in peft_model.named_parameters() if not torch.equal(p, before[n])}
    assert changed and changed <= names

    paper = apply_lora(_tiny_lm(60), "paper")
    assert trainable_parameters(paper) == n_layers * 3 * 16 * (d + d)
    assert not any(
        "o_proj.lora" in n or "lm_head" in n for n, p in paper.named_parameters() if p.requires_grad
    )


def _tiny_chameleon_config(n_img: int = 16):  # type: ignore[no-untyped-def]
    import transformers

    vocab_map = {"<pad>": 0, "<s>": 1, "</s>": 2, "<image>": 3}
    for i in range(n_img):  # Chameleon spells code i as IMGIMG + its digits as letters (0 -> A) + Z
        vocab_map["IMGIMG" + "".join(chr(ord("A") + int(c)) for c in str(i)) + "Z"] = 10 + i
    vq = {
        "embed_dim": 8,
        "num_embeddings": n_img,
        "latent_channels": 32,
        "resolution": 32,
        "base_channels": 32,
        "channel_multiplier": [1, 2],
        "num_res_blocks": 1,
        "attn_resolutions": [],
    }
    return transformers.ChameleonConfig(
        vocab_size=40,
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_key_value_heads=2,
        vq_config=vq,
        vocabulary_map=vocab_map,
        max_position_embeddings=128,
    )


def test_anole_adapter_unmasks_image_logits_and_takes_both_lora_presets(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import transformers

    from lcvn_bench.models.uni import anole

    cfg = _tiny_chameleon_config()
    torch.manual_seed(0)
    ours = anole.anole_class()(cfg).eval()
    upstream = transformers.ChameleonForConditionalGeneration(cfg).eval()
    upstream.load_state_dict(ours.state_dict())
    ids = torch.tensor([[1, 5, 6, 7]])
    img = anole.image_token_ids(ours)
    assert img == list(range(10, 26))
    with torch.no_grad():
        a, b = ours(input_ids=ids).logits, upstream(input_ids=ids).logits
    assert bool((b[..., img] == torch.finfo(b.dtype).min).all())  # upstream cannot emit image tokens
    assert bool(torch.isfinite(a[..., img]).all()) and float(a[..., img].abs().sum()) > 0
    text = [i for i in range(40) if i not in img]
    assert torch.allclose(a[..., text], b[..., text])
    gen = ours.generate(input_ids=ids, max_new_tokens=12, do_sample=False)
    assert gen.shape[1] == 16

    # the real loader path: from_pretrained on a saved checkpoint, then the release LoRA
    ours.save_pretrained(tmp_path / "anole-tiny")
    loaded = anole.load_anole(
        str(tmp_path / "anole-tiny"), with_processor=False, dtype="float32", image_size=32
    )
    model = loaded["model"]
    h, kv = 32, 32 // 4 * 2  # k_proj / v_proj map 32 -> 2 kv heads x 8
    per_layer = 8 * ((h + h) + (h + kv) + (h + kv) + (h + h))
    assert anole.trainable_parameters(model) == 2 * per_layer + 40 * 32
    vq = loaded["vq"]
    assert vq.tokens_per_frame == 16 * 16 and vq.n_codes == 16
    codes = vq.encode(np.zeros((2, 40, 40, 3), np.uint8))
    assert codes.shape == (2, 256) and int(codes.max()) < 16
    with pytest.raises(Exception, match="no decoder"):
        vq.decode(codes)
    paper = anole.apply_lora(anole.anole_class()(cfg), "paper")
    assert anole.trainable_parameters(paper) == 2 * 16 * ((h + h) + (h + kv) + (h + kv))


# --------------------------------------------------------------------------------------------------
# The patch VQ


def test_patch_vq_fits_decodes_and_round_trips() -> None:
    rng = np.random.default_rng(0)
    # frames made of four flat colours per quadrant: a 16-code VQ on 8x8 patches can be exact
    palette = rng.integers(0, 255, (6, 3))
    frames = np.zeros((30, 32, 32, 3), np.uint8)
    for f in frames:
        for qy in range(4):
            for qx in range(4):
                f[qy * 8 : qy * 8 + 8, qx * 8 : qx * 8 + 8] = palette[rng.integers(0, 6)]
    vq = PatchKMeansVQ(image_size=32, patch=8, n_codes=8)
    err = vq.fit(frames, seed=0)
    assert err < 1e-6
    codes = vq.encode(frames)
    assert codes.shape == (30, 16)
    back = vq.decode(codes, size=32)
    assert np.abs(back.astype(int) - frames.astype(int)).max() <= 1
    assert vq.decode(codes).shape == (30, 256, 256, 3)
    # a k-means patch VQ is idempotent: after one encode -> decode, more round trips change no pixel,
    # so the release's round-trip augmentation does nothing here (it does for a learned VQGAN)
    once = vq.round_trip(frames, 1)
    # pixels in [0, 1] re-encoded to the same codes decode to the same centroids: the same float32
    # operations, so at most a rounding of a value <= 1 apart (8 eps allowed)
    assert torch.allclose(vq.round_trip(frames, 3), once, rtol=0, atol=f32(1.0, 8))
    assert torch.allclose(vq.decode_small(vq.encode(once)), once, rtol=0, atol=f32(1.0, 8))


def test_samples_follow_the_released_layout_with_and_without_round_trips() -> None:
    from lcvn_bench.models.uni.model import LcvnUni, UniConfig, UniTrajectory
    from lcvn_bench.models.uni.vq import frames_to_tensor

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (6, 32, 32, 3), dtype=np.uint8)
    texts = ["go left at the door"]
    plain = LcvnUni.create(UniConfig(vq_codes=16), frames, texts)
    aug = LcvnUni.create(UniConfig(vq_codes=16, vq_round_trips=8), frames, texts)
    small = frames_to_tensor(frames, 32)
    traj = UniTrajectory(
        "t", plain.vq.encode(small), rng.normal(0, 0.1, (5, 3)), {"concise": texts[0]}, small
    )
    import random

    for k in range(6):
        x0, y0 = plain.sample(traj, k, texts[0])
        x1, y1 = aug.sample(traj, k, texts[0], random.Random(k))
        assert len(x0) == len(x1) and y0 == y1  # the augmentation touches the input frames only
        target = [plain.vocab.piece(i) for i in y0 if i != -100]
        if k == 5:  # the last frame's target is "Stop" and the same frame again
            assert target[0] == "Stop" and target[2 : 2 + 16] == [
                f"<img_{c}>" for c in traj.codes[5].tolist()
            ]
        else:
            assert target[:4] == ["Move", "by", "dx", ":"]
            assert plain.bins.decode([target[4], target[8], target[12]]) == [
                plain.bins.value(t)[1] for t in plain.bins.encode(traj.actions[k])
            ]
            nxt = target[target.index("<boi>") + 1 : target.index("<eoi>")]
            assert nxt == [f"<img_{c}>" for c in traj.codes[k + 1].tolist()]
        assert target[-1] == "<eos>"
