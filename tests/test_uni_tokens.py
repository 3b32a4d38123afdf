"""LCVN-Uni's text side: the action bin tokenizer, the prompt and the tiny vocabulary (no torch)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lcvn_bench.errors import UsageError
from lcvn_bench.models.uni.action_tokens import ActionBinTokenizer, BinSpec
from lcvn_bench.models.uni.prompt import PromptConfig, build_prompt, release_prompt, start_pose_text
from lcvn_bench.models.uni.vocab import BOI, EOI, UNK, UniVocab, split_words

DATA = Path(__file__).parent / "data" / "uni"


def test_released_vocabulary_size_and_order() -> None:
    tok = ActionBinTokenizer()
    vocab = tok.vocabulary
    assert len(vocab) == 1554 == len(set(vocab))
    assert len(tok.dim_tokens("dx")) == 494 and len(tok.dim_tokens("dyaw")) == 566
    # release order per dimension: pos 00..N then neg 00..N; dx, dy, dyaw
    assert vocab[0] == "<dx_pos_bin_00>" and vocab[246] == "<dx_pos_bin_246>"
    assert vocab[247] == "<dx_neg_bin_00>" and vocab[493] == "<dx_neg_bin_246>"
    assert vocab[494] == "<dy_pos_bin_00>"
    assert vocab[988] == "<dyaw_pos_bin_00>" and vocab[-1] == "<dyaw_neg_bin_282>"


def test_release_encoding_matches_floor_of_abs_over_step() -> None:
    tok = ActionBinTokenizer()
    rng = np.random.default_rng(0)
    for v in rng.uniform(-2.46, 2.46, 2000):
        want = f"<dx_{'pos' if v >= 0 else 'neg'}_bin_{math.floor(abs(v) / 0.01):02d}>"
        assert tok.token(v, "dx") == want
    assert tok.action_text([0.123, -0.031, 0.05]) == (
        "Move by dx: <dx_pos_bin_12>, dy: <dy_neg_bin_03>, dyaw: <dyaw_pos_bin_05>"
    )
    assert tok.action_text(None) == "Stop"


@pytest.mark.parametrize("exact", [False, True])
def test_round_trip_over_the_whole_range(exact: bool) -> None:
    tok = ActionBinTokenizer(BinSpec(exact_multiples=exact))
    for dim, hi in (("dx", 2.46), ("dy", 2.46), ("dyaw", 2.82)):
        values = np.concatenate([np.linspace(-hi, hi, 4001), np.random.default_rng(1).uniform(-hi, hi, 4000)])
        for v in values:
            d, back = tok.value(tok.token(v, dim))
            assert d == dim
            # truncation toward zero: same sign (or the zero bin), |back| <= |v| < |back| + step
            assert abs(back) <= abs(v) + 1e-9
            assert abs(v) - abs(back) < 0.01 + 1e-9
            assert back == 0 or math.copysign(1, back) == math.copysign(1, v)
    assert tok.clip_counts == {}


def test_exact_multiples_documented_both_ways() -> None:
    release = ActionBinTokenizer()
    fixed = ActionBinTokenizer(BinSpec(exact_multiples=True))
    low = []
    for i in range(247):
        v = i / 100  # the double nearest to the decimal i * 0.01
        assert fixed.index_of(v, "dx")[1] == i
        assert fixed.index_of(-v, "dx")[1] == i
        got = release.index_of(v, "dx")[1]
        assert got in (i, i - 1)
        if got == i - 1:
            low.append(i)
    # the released floor(|v| / 0.01) puts these exact multiples one bin low (models.md 3.2: 28 of 247)
    assert len(low) == 28 and low[:5] == [29, 47, 57, 58, 59]
    assert release.token(0.29, "dx") == "<dx_pos_bin_28>"
    assert fixed.token(0.29, "dx") == "<dx_pos_bin_29>"


def test_out_of_range_values_are_clipped_and_counted() -> None:
    tok = ActionBinTokenizer()
    assert tok.encode([3.0, -9.0, 3.5]) == ["<dx_pos_bin_246>", "<dy_neg_bin_246>", "<dyaw_pos_bin_282>"]
    assert tok.encode([0.1, 0.0, -2.83]) == ["<dx_pos_bin_10>", "<dy_pos_bin_00>", "<dyaw_neg_bin_282>"]
    assert tok.clip_counts == {"dx": 1, "dy": 1, "dyaw": 2} and tok.encoded == 6
    vocab = set(tok.vocabulary)
    for v in (-100.0, -2.4600001, 2.47, 1e9):
        assert tok.token(v, "dx") in vocab
    with pytest.raises(UsageError, match="finite"):
        tok.token(float("nan"), "dx")


def test_decoding_rejects_tokens_outside_the_vocabulary() -> None:
    tok = ActionBinTokenizer()
    assert tok.decode(["<dyaw_neg_bin_05>", "<dx_pos_bin_12>", "<dy_neg_bin_00>"]) == [0.12, 0.0, -0.05]
    with pytest.raises(UsageError, match="outside"):
        tok.value("<dx_pos_bin_247>")
    with pytest.raises(UsageError, match="no dy"):
        tok.decode(["<dx_pos_bin_01>", "<dyaw_pos_bin_01>"])
    assert tok.parse_text("Stop <image>") is None
    assert tok.parse_text("Move by dx: <dx_neg_bin_26>, dy: <dy_pos_bin_14>, dyaw: <dyaw_pos_bin_05>") == [
        -0.26,
        0.14,
        0.05,
    ]


def test_prompt_is_the_released_template() -> None:
    # tests/data/uni/release_prompt.txt was rendered by the release's build_instruction_prompt
    want = (DATA / "release_prompt.txt").read_text(encoding="utf-8")
    pose = start_pose_text([1.25, -0.5, 0.1])
    instr = "Walk past the red door and stop by the bench"
    assert release_prompt(pose, (-2.46, 2.46), (-2.82, 2.82), instr) == want
    got = build_prompt(
        PromptConfig(),
        start_pose=[1.25, -0.5, 0.1],
        dxy_range=(-2.46, 2.46),
        dyaw_range=(-2.82, 2.82),
        instruction=instr,
    )
    assert got == want
    assert got.count("<image>") == 2


def test_prompt_options() -> None:
    kw = {
        "start_pose": [0, 0, 0],
        "dxy_range": (-1.0, 1.0),
        "dyaw_range": (-0.5, 0.5),
        "instruction": "turn left",
    }
    k2 = build_prompt(PromptConfig(context_frames=2), **kw)
    assert k2.count("<image>") == 3 and "Previous Observation: <image>" in k2
    compact = build_prompt(PromptConfig(template="compact"), **kw)
    assert (
        compact == "- Start Observation: <image>\n- Current Observation: <image>\nInstruction: turn left.\n"
    )
    blind = build_prompt(PromptConfig(use_instruction=False), **kw)
    assert (
        "Instruction:" not in blind and "turn left" not in blind and "Range of dyaw: [-0.50, 0.50]" in blind
    )


def test_vocab_layout_and_image_expansion() -> None:
    bins = ActionBinTokenizer().vocabulary
    v = UniVocab.build(["Start Observation: <image> go left, then stop."], bins, n_codes=8)
    assert v.image_offset == v.bin_offset + 1554 and v.size == v.image_offset + 8
    ids = v.encode("go <image> left <dx_pos_bin_03> zebra", images=[[0, 7]])
    assert ids[0] == v.id_of("go")
    assert ids[1:5] == [BOI, v.image_offset, v.image_offset + 7, EOI]
    assert ids[6] == v.bin_offset + 3 and ids[7] == UNK
    assert [v.piece(i) for i in ids[5:7]] == ["left", "<dx_pos_bin_03>"]
    assert split_words("x=1.250,") == ["x", "=", "1", ".", "2", "5", "0", ","]
    with pytest.raises(UsageError):
        v.encode("<image> <image>", images=[[0]])
    assert UniVocab.from_json(v.to_json()) == v
