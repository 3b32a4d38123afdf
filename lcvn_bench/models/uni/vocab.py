"""The tiny preset's token vocabulary: words, the action bin tokens and the image codes in one id space.

Layout (ids in this order): the specials ``<pad> <bos> <eos> <unk> <boi> <eoi>``, the words (sorted),
the bin tokens (``ActionBinTokenizer.vocabulary`` order), then one id per image code. Image positions
are therefore one id range (``image_offset .. image_offset + n_codes``), as Anole's are, and every
``<image>`` placeholder of a text becomes ``<boi>``, the frame's codes, ``<eoi>``.

Words are split as ``[A-Za-z]+``, single digits and single punctuation marks, so numbers of any
value are spelled with 10 digit tokens. A word not seen when the vocabulary was built is ``<unk>``
(the vocabulary is built from the prompt template and the training instructions).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from lcvn_bench.errors import ConfigError, UsageError

SPECIALS = ("<pad>", "<bos>", "<eos>", "<unk>", "<boi>", "<eoi>")
PAD, BOS, EOS, UNK, BOI, EOI = range(len(SPECIALS))
_SPLIT = re.compile(r"<image>|<(?:dx|dy|dyaw)_(?:pos|neg)_bin_\d+>|[A-Za-z]+|\d|[^\sA-Za-z\d]")


def split_words(text: str) -> list[str]:
    """The tiny tokenizer's pieces of ``text`` (``<image>`` and bin tokens kept whole)."""
    return _SPLIT.findall(text)


@dataclass(frozen=True)
class UniVocab:
    """The id space of the tiny preset (see the module docstring)."""

    words: tuple[str, ...]
    bin_tokens: tuple[str, ...]
    n_codes: int

    @staticmethod
    def build(texts: Iterable[str], bin_tokens: Sequence[str], n_codes: int) -> UniVocab:
        found: set[str] = set()
        for t in texts:
            found.update(w for w in split_words(t) if not (len(w) > 1 and w.startswith("<")))
        words = tuple(sorted(found))
        return UniVocab(words=words, bin_tokens=tuple(bin_tokens), n_codes=int(n_codes))

    def __post_init__(self) -> None:
        if len(set(self.words)) != len(self.words) or len(set(self.bin_tokens)) != len(self.bin_tokens):
            raise ConfigError("vocabulary has duplicate entries")
        index = {w: len(SPECIALS) + i for i, w in enumerate(self.words)}
        index.update({b: self.bin_offset + i for i, b in enumerate(self.bin_tokens)})
        object.__setattr__(self, "_index", index)

    @property
    def bin_offset(self) -> int:
        return len(SPECIALS) + len(self.words)

    @property
    def image_offset(self) -> int:
        return self.bin_offset + len(self.bin_tokens)

    @property
    def size(self) -> int:
        return self.image_offset + self.n_codes

    def id_of(self, piece: str) -> int:
        """The id of a word or bin token (``<unk>`` for an unknown word; an unknown bin token is an error)."""
        i = self._index.get(piece)  # type: ignore[attr-defined]
        if i is None:
            if piece.startswith("<") and piece.endswith(">") and "_bin_" in piece:
                raise UsageError(f"{piece} is not in the vocabulary")
            return UNK
        return int(i)

    def piece(self, i: int) -> str:
        if i < len(SPECIALS):
            return SPECIALS[i]
        if i < self.bin_offset:
            return self.words[i - len(SPECIALS)]
        if i < self.image_offset:
            return self.bin_tokens[i - self.bin_offset]
        return f"<img_{i - self.image_offset}>"

    def encode(self, text: str, images: Sequence[Any] = ()) -> list[int]:
        """Ids of ``text``; its k-th ``<image>`` becomes ``<boi>``, the codes of ``images[k]``, ``<eoi>``."""
        out: list[int] = []
        k = 0
        for w in split_words(text):
            if w == "<image>":
                if k >= len(images):
                    raise UsageError(
                        f"the text has more <image> placeholders than the {len(images)} frames given"
                    )
                out.append(BOI)
                out.extend(int(c) + self.image_offset for c in images[k])
                out.append(EOI)
                k += 1
            else:
                out.append(self.id_of(w))
        if k != len(images):
            raise UsageError(f"{len(images)} frames given for {k} <image> placeholders")
        return out

    def to_json(self) -> dict[str, Any]:
        return {"words": list(self.words), "bin_tokens": list(self.bin_tokens), "n_codes": self.n_codes}

    @staticmethod
    def from_json(d: dict[str, Any]) -> UniVocab:
        return UniVocab(words=tuple(d["words"]), bin_tokens=tuple(d["bin_tokens"]), n_codes=int(d["n_codes"]))
