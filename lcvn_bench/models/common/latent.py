"""Latent codecs behind one interface: RGB frames <-> the tensors a model diffuses.

- ``pixels``: frames resized to ``size`` x ``size`` and scaled to [-1, 1]; ``unshuffle`` r > 1 folds
  r x r pixel blocks into channels (``pixel_unshuffle``). The tiny presets' codec: no weights.
- ``sd-vae``: diffusers ``AutoencoderKL`` (256 px -> 4 x 32 x 32), latents standardised per channel
  with the release's statistics (not SD's 0.18215 scale). The full presets' codec. The release
  trains its own VAE of this layout; any ``AutoencoderKL`` folder or Hub id loads here.

``decode`` always returns 256 x 256 uint8 RGB (the protocol's frame size).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from lcvn_bench.errors import ConfigError
from lcvn_bench.optional import require

#: The release's per-channel latent statistics (``dataset/lcvn.yaml``).
RELEASED_LATENT_MEAN = (-0.0789, -0.4896, -0.4124, 0.3865)
RELEASED_LATENT_STD = (3.790, 12.419, 6.931, 5.671)
OUT_SIZE = 256


def _to_float(frames: np.ndarray, size: int) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, 3, size, size) float in [-1, 1] (antialiased area resize)."""
    x = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float() / 127.5 - 1.0
    if x.shape[-2:] != (size, size):
        x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
    return x


def _to_u8(x: torch.Tensor) -> np.ndarray:
    """(N, 3, h, w) in [-1, 1] -> (N, 256, 256, 3) uint8 (bicubic up-sampling)."""
    if x.shape[-2:] != (OUT_SIZE, OUT_SIZE):
        x = F.interpolate(x.float(), size=(OUT_SIZE, OUT_SIZE), mode="bicubic", align_corners=False)
    u8 = ((x.clamp(-1, 1) + 1) * 127.5).round().to(torch.uint8)
    return u8.permute(0, 2, 3, 1).cpu().numpy()


class LatentCodec(ABC):
    """Frames (N, H, W, 3) uint8 <-> latents (N, C, h, w) float."""

    name: str

    @property
    @abstractmethod
    def latent_shape(self) -> tuple[int, int, int]:
        """(C, h, w) of one frame's latent."""

    @abstractmethod
    def encode(self, frames: np.ndarray) -> torch.Tensor: ...

    @abstractmethod
    def decode(self, latents: torch.Tensor) -> np.ndarray: ...

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "latent_shape": list(self.latent_shape)}


class PixelCodec(LatentCodec):
    """Down-sampled pixels in [-1, 1], optionally pixel-unshuffled by ``unshuffle``."""

    name = "pixels"

    def __init__(self, size: int = 16, unshuffle: int = 1) -> None:
        if size % unshuffle:
            raise ConfigError(f"pixel codec: size {size} is not a multiple of unshuffle {unshuffle}")
        self.size, self.unshuffle = size, unshuffle

    @property
    def latent_shape(self) -> tuple[int, int, int]:
        r = self.unshuffle
        return (3 * r * r, self.size // r, self.size // r)

    def encode(self, frames: np.ndarray) -> torch.Tensor:
        x = _to_float(frames, self.size)
        return F.pixel_unshuffle(x, self.unshuffle) if self.unshuffle > 1 else x

    def decode(self, latents: torch.Tensor) -> np.ndarray:
        x = F.pixel_shuffle(latents, self.unshuffle) if self.unshuffle > 1 else latents
        return _to_u8(x)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "size": self.size, "unshuffle": self.unshuffle}


class AutoencoderKLCodec(LatentCodec):
    """diffusers ``AutoencoderKL`` at 256 px; latents (z - mean) / std per channel (the release's stats)."""

    name = "sd-vae"

    def __init__(
        self,
        model: str | Any = "stabilityai/sd-vae-ft-ema",
        mean: tuple[float, ...] = RELEASED_LATENT_MEAN,
        std: tuple[float, ...] = RELEASED_LATENT_STD,
        device: str = "cpu",
    ) -> None:
        diffusers = require("diffusers", extra="models", purpose="the AutoencoderKL latent codec")
        self.model_name = model if isinstance(model, str) else "<module>"
        self.vae = diffusers.AutoencoderKL.from_pretrained(model) if isinstance(model, str) else model
        self.vae = self.vae.eval().to(device).requires_grad_(False)
        self.device = device
        self.mean = torch.tensor(mean, dtype=torch.float32).view(1, -1, 1, 1)
        self.std = torch.tensor(std, dtype=torch.float32).view(1, -1, 1, 1)
        c = int(self.vae.config.latent_channels)
        down = 2 ** (len(self.vae.config.block_out_channels) - 1)
        if len(mean) != c or len(std) != c:
            raise ConfigError(f"sd-vae codec: {c} latent channels but {len(mean)} means / {len(std)} stds")
        self._shape = (c, OUT_SIZE // down, OUT_SIZE // down)

    @property
    def latent_shape(self) -> tuple[int, int, int]:
        return self._shape

    def encode(self, frames: np.ndarray) -> torch.Tensor:
        with torch.inference_mode():
            x = _to_float(frames, OUT_SIZE).to(self.device)
            z = self.vae.encode(x).latent_dist.mode().float().cpu()  # the posterior mean
        return (z - self.mean) / self.std

    def decode(self, latents: torch.Tensor) -> np.ndarray:
        with torch.inference_mode():
            z = (latents.float().cpu() * self.std + self.mean).to(self.device)
            return _to_u8(self.vae.decode(z).sample)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "model": self.model_name}


def make_codec(name: str, **options: Any) -> LatentCodec:
    if name == "pixels":
        return PixelCodec(**options)
    if name == "sd-vae":
        return AutoencoderKLCodec(**options)
    raise ConfigError(f"unknown latent codec {name!r}", hint="choose pixels or sd-vae")
