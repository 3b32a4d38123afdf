"""Checkpoints that travel: safetensors + config JSON through huggingface_hub's ``PyTorchModelHubMixin``.

A model class is ``class M(nn.Module, PyTorchModelHubMixin)`` whose ``__init__`` takes one
dataclass ``config``; the mixin writes ``config.json`` (the dataclass) and ``model.safetensors``
(every parameter: nothing is dropped at save time, unlike the release, which loses its action
encoder and text projection) and loads both back with strict key matching.

A checkpoint reference is one of:

- ``demo``: the checkpoint bundled in the package (``lcvn_bench/models/checkpoints/<name>``);
- a local folder: a saved model (``config.json``) or a training run (its ``model/``: EMA weights);
- a Hub id ``org/name`` (downloaded through huggingface_hub; ``revision`` pins a commit).
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Any, TypeVar

from lcvn_bench.errors import UsageError

M = TypeVar("M")

BUNDLED = Path(__file__).parent / "checkpoints"
WEIGHTS = "model.safetensors"
#: What ``--checkpoint`` takes, for every message that refuses one.
ACCEPTED = (
    "a saved model folder (config.json + model.safetensors), a training run folder (its model/), "
    "'demo', or a Hub id org/name"
)
_PICKLE_NOTE = "pickle checkpoints (.pt, .pth, .bin, .ckpt) are never loaded: unpickling can run code"


def bundled_checkpoint(name: str) -> Path:
    """The folder of the bundled checkpoint ``name`` (an error naming the ones that exist)."""
    path = BUNDLED / name
    if not (path / "config.json").is_file():
        have = (
            sorted(p.name for p in BUNDLED.iterdir() if (p / "config.json").is_file())
            if BUNDLED.is_dir()
            else []
        )
        raise UsageError(
            f"no bundled checkpoint {name!r}",
            hint=f"bundled: {', '.join(have) or 'none'}; or pass a run folder",
        )
    return path


def resolve_checkpoint(ref: str | Path, demo_name: str = "") -> str:
    """A local folder or a Hub id for ``ref`` (see the module doc)."""
    ref_s = str(ref)
    if ref_s == "demo":
        if not demo_name:
            raise UsageError(
                "this model has no bundled demo checkpoint", hint="pass --checkpoint RUN_OR_HUB_ID"
            )
        return str(bundled_checkpoint(demo_name))
    path = Path(ref_s)
    if path.is_file():
        raise UsageError(
            f"checkpoint {path}: a file, not a checkpoint folder",
            hint=f"accepted: {ACCEPTED}; {_PICKLE_NOTE}",
        )
    if path.exists():
        if (path / "config.json").is_file():
            return str(path)
        if (path / "model" / "config.json").is_file():
            return str(path / "model")
        raise UsageError(
            f"{path} holds no model (no config.json, no model/config.json)",
            hint=f"accepted: {ACCEPTED} (lcvn-bench train --out writes a run folder)",
        )
    if ref_s.count("/") == 1 and not ref_s.startswith((".", "/")):
        return ref_s  # a Hub id
    raise UsageError(f"checkpoint {ref_s!r}: no such folder, and not a Hub id (org/name)")


def load_model(
    cls: type[M], ref: str | Path, *, demo_name: str = "", revision: str | None = None, **kw: Any
) -> M:
    """``cls.from_pretrained`` on the resolved reference, strict key matching."""
    where = resolve_checkpoint(ref, demo_name)
    folder = Path(where)
    if folder.is_dir() and not (folder / WEIGHTS).is_file():
        others = sorted(
            p.name for p in folder.iterdir() if p.suffix in (".pt", ".pth", ".bin", ".ckpt", ".pkl")
        )
        found = f" (it holds {', '.join(others[:3])}: a pickle checkpoint)" if others else ""
        raise UsageError(
            f"checkpoint {where}: no {WEIGHTS}{found}", hint=f"accepted: {ACCEPTED}; {_PICKLE_NOTE}"
        )
    try:
        # huggingface_hub's mixin print()s "Loading weights from local directory" for every local
        # folder: kept out of the command's output (a predictions run loads several models)
        with contextlib.redirect_stdout(io.StringIO()):
            return cls.from_pretrained(where, revision=revision, strict=True, **kw)  # type: ignore[attr-defined]
    except Exception as exc:  # any failure to load is the checkpoint's: one line, never a traceback
        raise UsageError(
            f"cannot load checkpoint {where}: {_reason(exc)}", hint=f"accepted: {ACCEPTED}"
        ) from None


def _reason(exc: BaseException) -> str:
    """One line of why a checkpoint did not load; a loader's advice to unpickle is never passed on."""
    text = " ".join(str(exc).split())
    if "weights_only" in text or "pickle" in type(exc).__name__.lower() or "unpickl" in text.lower():
        return f"it holds a pickle checkpoint; {_PICKLE_NOTE}"
    text = text if len(text) <= 240 else text[:237] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def push_model(model: Any, repo_id: str, *, private: bool = True, commit_message: str = "") -> str:
    """Upload a model (config + safetensors + card) to the Hub; returns the commit URL."""
    return str(model.push_to_hub(repo_id, private=private, commit_message=commit_message or "Upload model"))
