"""LPIPS and DreamSim with explicit, verified weight locations. Nothing is ever downloaded.

Weight files are checked BEFORE a model is built: each must exist and its SHA-256 must equal the
published file's, pinned in ``PINNED_SHA256`` (the one place; the hashes go into scores.json under
``environment.weights``). A missing, unpinned or different file makes the metric null (listed in
``skipped_metrics`` with the one-line reason) or, with ``strict_weights``, an ``EnvironmentProblem``
(exit 3); a fake file is never handed to ``torch.load``. While a model is built, torch.hub's
downloader is replaced by one that raises, and torch.hub's directory (which DreamSim changes
globally) is restored afterwards.

Where the files live (from the installed packages' source):
- LPIPS alex v0.1: the AlexNet trunk comes from torchvision ``alexnet(pretrained=True)``, i.e.
  ``$TORCH_HOME/hub/checkpoints/alexnet-owt-7be5be79.pth``; the linear layers ship inside the lpips
  package as ``lpips/weights/v0.1/alex.pth`` (or ``--lpips-weights FILE``).
- DreamSim ensemble, ``cache_dir``: ``dino_vitb16_pretrain.pth``, ``clip_vitb16_pretrain.pth.tar``,
  ``open_clip_vitb16_pretrain.pth.tar``, ``ensemble_lora/`` (adapter config + weights), plus the DINO
  torch-hub repo ``facebookresearch_dino_main/`` (hubconf.py, vision_transformer.py, utils.py) and its
  checkpoint
  ``checkpoints/dino_vitbase16_pretrain.pth`` (torch.hub's dir is set to ``cache_dir``).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import EnvironmentProblem
from lcvn_bench.hashing import sha256_file
from lcvn_bench.optional import require

ALEXNET_FILE = "alexnet-owt-7be5be79.pth"
LPIPS_LINEAR = "lpips/weights/v0.1/alex.pth"

#: SHA-256 of every file LPIPS and DreamSim load, by the name this module knows it by.
#: - AlexNet: torchvision's published ``alexnet-owt-7be5be79.pth`` (torchvision names a file after
#:   the first 8 hex digits of its SHA-256: ``7be5be79``).
#: - LPIPS v0.1 linear layers for alex: the file shipped in the lpips package (0.1.4).
#: - DreamSim (``dreamsim_ensemble_checkpoint.zip`` of the v0.2.0 release, the DINO torch-hub repo
#:   and checkpoint): no SHA-256 is published for these files, so none is pinned here (None) and
#:   DreamSim is refused until a user who has verified their copy pins them with
#:   ``LCVN_BENCH_WEIGHT_PINS`` (a JSON file {name: sha256}; it can add pins, never change one).
PINNED_SHA256: dict[str, str | None] = {
    ALEXNET_FILE: "7be5be791159472b1fbf3c69796f7cb30dca7ad8466c2df70058c37116cdee02",
    LPIPS_LINEAR: "df73285e35b22355a2df87cdb6b70b343713b667eddbda73e1977e0c860835c0",
    "dino_vitb16_pretrain.pth": None,
    "clip_vitb16_pretrain.pth.tar": None,
    "open_clip_vitb16_pretrain.pth.tar": None,
    "ensemble_lora/adapter_config.json": None,
    "ensemble_lora/adapter_model.safetensors": None,
    "ensemble_lora/adapter_model.bin": None,
    "facebookresearch_dino_main/hubconf.py": None,
    "facebookresearch_dino_main/vision_transformer.py": None,
    "facebookresearch_dino_main/utils.py": None,
    "checkpoints/dino_vitbase16_pretrain.pth": None,
}
PINS_ENV = "LCVN_BENCH_WEIGHT_PINS"
DREAMSIM_FILES = (
    "dino_vitb16_pretrain.pth",
    "clip_vitb16_pretrain.pth.tar",
    "open_clip_vitb16_pretrain.pth.tar",
    "ensemble_lora/adapter_config.json",
    "facebookresearch_dino_main/hubconf.py",
    # hubconf.py imports these two: code torch.hub runs, so pinned like the weights
    "facebookresearch_dino_main/vision_transformer.py",
    "facebookresearch_dino_main/utils.py",
    "checkpoints/dino_vitbase16_pretrain.pth",
)
DREAMSIM_ADAPTER = ("ensemble_lora/adapter_model.safetensors", "ensemble_lora/adapter_model.bin")


@dataclass(frozen=True)
class PerceptualWeights:
    """Where LPIPS / DreamSim weights are. None = not given (the metric is skipped)."""

    torch_home: Path | None = None
    lpips_weights: Path | None = None  # LPIPS linear layers; default: the file shipped in lpips
    dreamsim_cache: Path | None = None
    device: str = "cpu"

    @classmethod
    def resolve(
        cls,
        torch_home: str | Path | None = None,
        lpips_weights: str | Path | None = None,
        dreamsim_cache: str | Path | None = None,
        device: str = "cpu",
    ) -> PerceptualWeights:
        """Options first, then LCVN_BENCH_TORCH_HOME / LCVN_BENCH_DREAMSIM_CACHE."""
        th = torch_home or os.environ.get("LCVN_BENCH_TORCH_HOME") or None
        dc = dreamsim_cache or os.environ.get("LCVN_BENCH_DREAMSIM_CACHE") or None
        return cls(
            Path(th) if th else None,
            Path(lpips_weights) if lpips_weights else None,
            Path(dc) if dc else None,
            device,
        )


@dataclass
class WeightCheck:
    ok: bool
    files: dict[str, str] = field(default_factory=dict)  # pinned name -> sha256 (checked)
    reason: str = ""


def pinned_sha256() -> dict[str, str | None]:
    """``PINNED_SHA256`` plus the user's pins from ``$LCVN_BENCH_WEIGHT_PINS`` for unpinned names."""
    pins = dict(PINNED_SHA256)
    path = os.environ.get(PINS_ENV)
    if not path:
        return pins
    try:
        extra = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise EnvironmentProblem(f"{PINS_ENV}={path}: not a readable JSON file ({exc})") from exc
    if not isinstance(extra, dict):
        raise EnvironmentProblem(f"{PINS_ENV}={path}: expected a JSON object {{file name: sha256}}")
    for name, digest in extra.items():
        if name not in pins:
            raise EnvironmentProblem(f"{PINS_ENV}: {name!r} is not a weight file LPIPS or DreamSim loads")
        if not (
            isinstance(digest, str) and len(digest) == 64 and all(c in "0123456789abcdef" for c in digest)
        ):
            raise EnvironmentProblem(f"{PINS_ENV}: {name!r} needs a lower-case hex SHA-256 (64 digits)")
        if pins[name] is not None and pins[name] != digest:
            raise EnvironmentProblem(
                f"{PINS_ENV}: {name!r} has a published SHA-256 pinned already; it cannot be changed"
            )
        pins[name] = digest
    return pins


def verify_files(files: dict[str, Path]) -> WeightCheck:
    """Hash every file and compare with its pin; the first problem is the (one-line) reason."""
    pins = pinned_sha256()
    out: dict[str, str] = {}
    for name, path in files.items():
        want = pins.get(name)
        if want is None:
            return WeightCheck(
                False,
                reason=f"{name}: no published SHA-256 is pinned for this file, refusing to load it "
                f"(pin a verified copy with {PINS_ENV})",
            )
        got = sha256_file(path)
        if got != want:
            return WeightCheck(
                False,
                reason=f"{path}: SHA-256 {got[:16]}... is not the published {name} ({want[:16]}...); "
                "refusing it (re-download the original file)",
            )
        out[name] = got
    return WeightCheck(True, out)


def _packaged_lpips_linear() -> Path | None:
    spec = importlib.util.find_spec("lpips")
    if spec is None or not spec.origin:
        return None
    return Path(spec.origin).parent / "weights" / "v0.1" / "alex.pth"


def check_lpips_weights(w: PerceptualWeights) -> WeightCheck:
    if importlib.util.find_spec("lpips") is None or importlib.util.find_spec("torch") is None:
        return WeightCheck(
            False, reason="packages lpips/torch not installed (pip install 'lcvn-bench[perceptual]')"
        )
    if w.torch_home is None:
        return WeightCheck(False, reason="no AlexNet weights given (--torch-home or LCVN_BENCH_TORCH_HOME)")
    linear = w.lpips_weights or _packaged_lpips_linear()
    files = {ALEXNET_FILE: w.torch_home / "hub" / "checkpoints" / ALEXNET_FILE}
    missing = [str(f) for f in (files[ALEXNET_FILE], linear) if f is None or not Path(f).is_file()]
    if missing or linear is None:
        return WeightCheck(False, reason=f"missing weight file(s): {', '.join(missing)}")
    files[LPIPS_LINEAR] = Path(linear)
    return verify_files(files)


def check_dreamsim_weights(w: PerceptualWeights) -> WeightCheck:
    if importlib.util.find_spec("dreamsim") is None or importlib.util.find_spec("torch") is None:
        return WeightCheck(
            False, reason="packages dreamsim/torch not installed (pip install 'lcvn-bench[perceptual]')"
        )
    if w.dreamsim_cache is None:
        return WeightCheck(
            False, reason="no DreamSim cache given (--dreamsim-cache or LCVN_BENCH_DREAMSIM_CACHE)"
        )
    root = w.dreamsim_cache
    need = [root / f for f in DREAMSIM_FILES]
    adapters = [root / f for f in DREAMSIM_ADAPTER if (root / f).is_file()]
    missing = [str(f) for f in need if not f.is_file()]
    if not adapters:
        missing.append(str(root / DREAMSIM_ADAPTER[0]))
    if missing:
        return WeightCheck(False, reason=f"missing DreamSim file(s): {', '.join(missing)}")
    return verify_files({f.relative_to(root).as_posix(): f for f in [*need, *adapters]})


@contextlib.contextmanager
def _offline_torch_hub(hub_dir: Path | None) -> Iterator[None]:
    """Forbid downloads while building; restore torch.hub's dir (DreamSim sets it globally)."""
    torch = require("torch", extra="perceptual", purpose="LPIPS / DreamSim")
    hub = torch.hub
    old_dir = hub.get_dir()
    old_dl = hub.download_url_to_file

    def _no_download(url: str, *a: Any, **k: Any) -> None:
        raise EnvironmentProblem(
            f"weights would be downloaded from {url}; downloads are disabled",
            hint="put the file in the weight folder given to the scorer",
        )

    hub.download_url_to_file = _no_download
    try:
        if hub_dir is not None:
            hub.set_dir(str(hub_dir))
        yield
    finally:
        hub.download_url_to_file = old_dl
        hub.set_dir(old_dir)


class FrameMetric:
    """A perceptual distance over batches of (N, 256, 256, 3) float images in [0, 1].

    ``verified`` is True only for models built from checked weight files; the scorer refuses to
    report numbers of an unverified model (e.g. random weights in tests).
    """

    name = ""

    def __init__(self, module: Any, verified: bool, files: dict[str, str] | None = None, device: str = "cpu"):
        self.module = module
        self.verified = verified
        self.files = dict(files or {})
        self.device = device

    def distances(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class LpipsMetric(FrameMetric):
    name = "lpips"

    def distances(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        torch = require("torch", extra="perceptual", purpose="LPIPS")
        with torch.no_grad():
            ta = (
                torch.from_numpy(np.ascontiguousarray(a.transpose(0, 3, 1, 2))).float().to(self.device) * 2
                - 1
            )
            tb = (
                torch.from_numpy(np.ascontiguousarray(b.transpose(0, 3, 1, 2))).float().to(self.device) * 2
                - 1
            )
            d = self.module(ta, tb)
        return d.reshape(-1).double().cpu().numpy()


class DreamSimMetric(FrameMetric):
    name = "dreamsim"

    def distances(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        torch = require("torch", extra="perceptual", purpose="DreamSim")
        with torch.no_grad():
            ta = torch.from_numpy(np.ascontiguousarray(a.transpose(0, 3, 1, 2))).float().to(self.device)
            tb = torch.from_numpy(np.ascontiguousarray(b.transpose(0, 3, 1, 2))).float().to(self.device)
            d = self.module(ta, tb)
        return d.reshape(-1).double().cpu().numpy()


def build_lpips(w: PerceptualWeights, check: WeightCheck) -> LpipsMetric:
    """Build LPIPS alex v0.1 from verified files (``check.ok`` must be True)."""
    if not check.ok:
        raise EnvironmentProblem(f"LPIPS weights not verified: {check.reason}")
    lpips = require("lpips", extra="perceptual", purpose="LPIPS")
    assert w.torch_home is not None
    with _offline_torch_hub(w.torch_home / "hub"):
        model = lpips.LPIPS(
            net="alex",
            version="0.1",
            model_path=str(w.lpips_weights) if w.lpips_weights else None,
            verbose=False,
        )
    return LpipsMetric(model.eval().to(w.device), verified=True, files=check.files, device=w.device)


def build_dreamsim(w: PerceptualWeights, check: WeightCheck) -> DreamSimMetric:
    """Build the DreamSim ensemble from verified files (``check.ok`` must be True)."""
    if not check.ok:
        raise EnvironmentProblem(f"DreamSim weights not verified: {check.reason}")
    dreamsim = require("dreamsim", extra="perceptual", purpose="DreamSim")
    assert w.dreamsim_cache is not None
    with _offline_torch_hub(w.dreamsim_cache), contextlib.redirect_stdout(None):
        model, _ = dreamsim.dreamsim(
            pretrained=True, device=w.device, cache_dir=str(w.dreamsim_cache), dreamsim_type="ensemble"
        )
    return DreamSimMetric(model, verified=True, files=check.files, device=w.device)
