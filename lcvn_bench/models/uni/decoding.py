"""Constrained decoding of one LCVN-Uni step ("predict both") with a KV cache.

One step emits the released target: ``Stop``, or ``Move by dx: <dx bin>, dy: <dy bin>, dyaw: <dyaw bin>``
followed by ``<boi>``, the next frame's image tokens and ``<eoi>``. ``StepGrammar`` lists, slot by
slot, the ids allowed there: the first slot is {Stop, Move}; the text between the bins is forced; an
action slot allows only that dimension's bin tokens; an image slot only image tokens. Nothing outside
a slot's set can be emitted, whatever the logits (property-tested with random logits). ``Stop`` ends
the episode. Runs of forced tokens are fed to the model in one chunk.

``decode_step`` works on any ``model(ids (1, T), cache) -> (logits (1, T, V), cache)``; with
``use_cache=False`` it re-runs the whole sequence for every token (the reference the cached path is
tested against).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import torch

from lcvn_bench.models.uni.action_tokens import DIMS, ActionBinTokenizer
from lcvn_bench.models.uni.vocab import BOI, EOI, UniVocab, split_words

Model = Callable[[torch.Tensor, Any], tuple[torch.Tensor, Any]]


@dataclass(frozen=True)
class StepGrammar:
    """The allowed ids of every slot of one step (see the module docstring)."""

    stop_id: int
    move_id: int
    slots: tuple[torch.Tensor, ...]  # after Move: allowed ids per slot (one id = forced)
    bin_slots: tuple[int, int, int]  # indices into ``slots`` of the dx, dy, dyaw bins
    image_slots: tuple[int, int]  # [start, end) indices into ``slots`` of the image tokens
    image_offset: int

    @staticmethod
    def for_vocab(vocab: UniVocab, bins: ActionBinTokenizer, tokens_per_frame: int) -> StepGrammar:
        # the released action text "Move by dx: <dx bin>, dy: <dy bin>, dyaw: <dyaw bin>", slot by slot
        pieces: list[str] = []
        for lead, dim in (("Move by dx:", "dx"), (", dy:", "dy"), (", dyaw:", "dyaw")):
            pieces += [*split_words(lead), dim.upper()]
        slots: list[torch.Tensor] = []
        bin_slots: list[int] = []
        for p in pieces[1:]:
            name = p.lower()
            if p.isupper() and name in DIMS:
                bin_slots.append(len(slots))
                slots.append(torch.tensor([vocab.id_of(t) for t in bins.dim_tokens(name)]))
            else:
                slots.append(torch.tensor([vocab.id_of(p)]))
        slots.append(torch.tensor([BOI]))
        start = len(slots)
        image_ids = torch.arange(vocab.image_offset, vocab.image_offset + vocab.n_codes)
        slots.extend(image_ids for _ in range(tokens_per_frame))
        end = len(slots)
        slots.append(torch.tensor([EOI]))
        return StepGrammar(
            stop_id=vocab.id_of("Stop"),
            move_id=vocab.id_of("Move"),
            slots=tuple(slots),
            bin_slots=(bin_slots[0], bin_slots[1], bin_slots[2]),
            image_slots=(start, end),
            image_offset=vocab.image_offset,
        )


@dataclass
class StepOutput:
    """One decoded step: ``stop``, or the three bin ids and the image codes of the next frame."""

    stop: bool
    bin_ids: tuple[int, int, int] | None
    codes: torch.Tensor | None  # (tokens_per_frame,) int64 codes (ids minus image_offset)
    ids: list[int]  # every emitted id, in order
    choice_logits: list[torch.Tensor]  # the (masked-to-slot) logits at each free choice, for tests


def _pick(
    logits: torch.Tensor, allowed: torch.Tensor, temperature: float, gen: torch.Generator | None
) -> int:
    sub = logits[allowed].float()
    if temperature <= 0:
        return int(allowed[int(sub.argmax())])
    probs = torch.softmax(sub / temperature, dim=-1)
    return int(allowed[int(torch.multinomial(probs, 1, generator=gen))])


@torch.no_grad()
def decode_step(
    model: Model,
    prompt_ids: Sequence[int],
    grammar: StepGrammar,
    *,
    cache: Any = None,
    prefix_ids: Sequence[int] = (),
    use_cache: bool = True,
    forced_bins: tuple[int, int, int] | None = None,
    temperature: float = 0.0,
    generator: torch.Generator | None = None,
) -> StepOutput:
    """Decode one step after ``prompt_ids``.

    ``cache`` holds ``prefix_ids`` already (a shared prompt prefix computed once per episode);
    ``forced_bins`` teacher-forces the action (imagination given the true action): the step then
    emits Move, those bins, and decodes only the image tokens freely.
    """
    seq = list(prefix_ids) + list(prompt_ids)
    fed = len(prefix_ids) if use_cache else 0
    kv = cache if use_cache else None

    def run(new: list[int]) -> torch.Tensor:
        nonlocal kv, fed
        if use_cache:
            logits, kv = model(torch.tensor([new]), kv)
        else:
            logits, _ = model(torch.tensor([seq]), None)
        fed = len(seq)
        return logits[0, -1]

    last = run(seq[fed:])
    out_ids: list[int] = []
    choice_logits: list[torch.Tensor] = []
    first = torch.tensor([grammar.stop_id, grammar.move_id])
    if forced_bins is not None:
        tok = grammar.move_id
    else:
        tok = _pick(last, first, temperature, generator)
        choice_logits.append(last[first])
    out_ids.append(tok)
    if tok == grammar.stop_id:
        return StepOutput(True, None, None, out_ids, choice_logits)
    slots = grammar.slots
    forced = dict(zip(grammar.bin_slots, forced_bins, strict=False)) if forced_bins is not None else {}
    pending = [tok]  # emitted but not yet fed to the model
    i = 0
    while True:
        while i < len(slots) and (len(slots[i]) == 1 or i in forced):
            t = int(forced[i]) if i in forced else int(slots[i][0])
            out_ids.append(t)
            pending.append(t)
            i += 1
        if i == len(slots):
            break
        seq.extend(pending)
        last = run(pending)
        tok = _pick(last, slots[i], temperature, generator)
        choice_logits.append(last[slots[i]])
        out_ids.append(tok)
        pending = [tok]
        i += 1
    body = out_ids[1:]  # one id per slot after Move
    b = tuple(body[j] for j in grammar.bin_slots)
    s, e = grammar.image_slots
    codes = torch.tensor(body[s:e]) - grammar.image_offset
    return StepOutput(False, (b[0], b[1], b[2]), codes, out_ids, choice_logits)


@torch.no_grad()
def decode_images_forced(
    model: Model,
    prompts: Sequence[Sequence[int]],
    grammar: StepGrammar,
    forced_bins: Sequence[tuple[int, int, int]],
    *,
    cache: Any = None,
    prefix_ids: Sequence[int] = (),
) -> torch.Tensor:
    """Greedy image codes (B, tokens_per_frame) of B teacher-forced steps, decoded as one batch.

    The prompts must have one length (one episode's queries do: same instruction, same number of
    image tokens). Row r equals ``decode_step(..., forced_bins=forced_bins[r]).codes`` (tested).
    ``cache`` (batch 1) holds ``prefix_ids``, shared by every row.
    """
    n = len(prompts)
    if n == 0:
        return torch.zeros(0, grammar.image_slots[1] - grammar.image_slots[0], dtype=torch.long)
    if len({len(p) for p in prompts}) != 1:
        raise ValueError("decode_images_forced needs prompts of one length")
    kv = None
    if cache is not None:
        kv = [(k.expand(n, -1, -1, -1), v.expand(n, -1, -1, -1)) for k, v in cache]
    start, end = grammar.image_slots
    rows = []
    for p, fb in zip(prompts, forced_bins, strict=True):
        forced = dict(zip(grammar.bin_slots, fb, strict=True))
        head = [forced.get(i, int(grammar.slots[i][0])) for i in range(start)]
        rows.append([*p, grammar.move_id, *head])
    logits, kv = model(torch.tensor(rows), kv)
    allowed = grammar.slots[start]
    codes = []
    for j in range(start, end):
        tok = allowed[logits[:, -1][:, allowed].argmax(-1)]
        codes.append(tok)
        if j + 1 < end:
            logits, kv = model(tok[:, None], kv)
    return torch.stack(codes, dim=1) - grammar.image_offset


@torch.no_grad()
def decode_steps_batched(
    model: Any, prompts: Sequence[Sequence[int]], grammar: StepGrammar
) -> list[StepOutput]:
    """Greedy ``decode_step`` of B prompts of any lengths at once (left padding, one KV cache).

    ``model`` is a ``TinyCausalLM`` (it takes ``pad``). Row r equals ``decode_step(model, prompts[r],
    grammar)`` (tested); a row that chose Stop keeps being fed Move's tokens, which are discarded.
    """
    n = len(prompts)
    if n == 0:
        return []
    width = max(len(p) for p in prompts)
    pad = torch.tensor([width - len(p) for p in prompts])
    ids = torch.tensor([[0] * (width - len(p)) + list(p) for p in prompts])
    logits, kv = model(ids, None, pad)
    last = logits[:, -1]
    first = torch.tensor([grammar.stop_id, grammar.move_id])
    tok = first[last[:, first].argmax(-1)]
    stopped = tok == grammar.stop_id
    emitted = [torch.full((n,), grammar.move_id)]
    pending = [emitted[0]]
    i = 0
    slots = grammar.slots
    while True:
        while i < len(slots) and len(slots[i]) == 1:
            t = torch.full((n,), int(slots[i][0]))
            emitted.append(t)
            pending.append(t)
            i += 1
        if i == len(slots):
            break
        logits, kv = model(torch.stack(pending, dim=1), kv, pad)
        allowed = slots[i]
        t = allowed[logits[:, -1][:, allowed].argmax(-1)]
        emitted.append(t)
        pending = [t]
        i += 1
    body = torch.stack(emitted[1:], dim=1)  # (B, slots)
    s, e = grammar.image_slots
    out = []
    for r in range(n):
        if bool(stopped[r]):
            out.append(StepOutput(True, None, None, [grammar.stop_id], []))
            continue
        b = tuple(int(body[r, j]) for j in grammar.bin_slots)
        ids_r = [grammar.move_id, *body[r].tolist()]
        out.append(StepOutput(False, (b[0], b[1], b[2]), body[r, s:e] - grammar.image_offset, ids_r, []))
    return out
