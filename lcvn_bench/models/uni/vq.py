"""Image tokenizers of LCVN-Uni behind one interface (``ImageTokenizer``).

- ``PatchKMeansVQ`` (tiny preset): frames are area-resized to ``image_size`` (default 32 px) and cut into
  ``patch`` x ``patch`` patches; each patch is the nearest of ``n_codes`` k-means centroids fitted on
  the training frames (k-means++ seeding, Lloyd iterations, deterministic by seed). Its codebook lives
  in pixel space, so L_imagine's codebook distances are distances between pixel patches.
- ``ChameleonVQ`` (full preset): the Chameleon/Anole VQGAN of ``transformers.ChameleonVQVAE``
  (448 px -> 28 x 28 = 784 tokens of 8,192 codes; 400 px -> 625). Upstream transformers ships the
  VQGAN *encoder* only, so it tokenizes frames and gives the codebook for L_imagine, but it cannot turn
  imagined tokens back into pixels: ``decode`` raises and says so.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray

from lcvn_bench.errors import ConfigError, EnvironmentProblem
from lcvn_bench.models.common.latent import LatentCodec

U8 = NDArray[np.uint8]


class ImageTokenizer(Protocol):
    """Frames <-> discrete codes. ``encode`` takes (N, H, W, 3) uint8 RGB."""

    n_codes: int
    tokens_per_frame: int

    def codebook(self) -> Any:
        """The code embeddings, a (n_codes, D) float tensor (for L_imagine's distance matrix)."""
        ...

    def encode(self, frames: U8) -> Any:
        """(N, H, W, 3) uint8 -> (N, tokens_per_frame) int64 tensor of codes."""
        ...

    def decode(self, codes: Any, size: int = 256) -> U8:
        """(N, tokens_per_frame) codes -> (N, size, size, 3) uint8 frames."""
        ...


def frames_to_tensor(frames: U8, size: int) -> Any:
    """(N, H, W, 3) uint8 -> (N, 3, size, size) float in [0, 1], area-resized."""
    x = torch.from_numpy(np.array(frames, dtype=np.uint8)).permute(0, 3, 1, 2).float() / 255.0
    if x.shape[-1] != size or x.shape[-2] != size:
        x = torch.nn.functional.interpolate(x, size=(size, size), mode="area")
    return x


def tensor_to_frames(x: Any, size: int) -> U8:
    """(N, 3, s, s) float in [0, 1] -> (N, size, size, 3) uint8 (bilinear upsampling)."""
    if x.shape[-1] != size:
        x = torch.nn.functional.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
    out = (x.clamp(0, 1) * 255.0 + 0.5).to(torch.uint8).permute(0, 2, 3, 1)
    return np.ascontiguousarray(out.cpu().numpy())


class SmallFrames(LatentCodec):
    """A ``models.data`` codec that only area-resizes frames to (3, size, size) floats in [0, 1].

    The VQ is fitted on these after reading (it must see the training frames first), then each
    trajectory's frames are quantised once.
    """

    name = "small-frames"

    def __init__(self, size: int) -> None:
        self.size = size

    @property
    def latent_shape(self) -> tuple[int, int, int]:
        return (3, self.size, self.size)

    def encode(self, frames: U8) -> torch.Tensor:
        return frames_to_tensor(frames, self.size)

    def decode(self, latents: torch.Tensor) -> U8:
        return tensor_to_frames(latents, 256)


class PatchKMeansVQ(torch.nn.Module):
    """The tiny preset's VQ: k-means centroids of pixel patches (see the module docstring)."""

    centroids: torch.Tensor

    def __init__(self, image_size: int = 32, patch: int = 8, n_codes: int = 256) -> None:
        super().__init__()
        if image_size % patch:
            raise ConfigError(f"VQ image_size {image_size} is not a multiple of patch {patch}")
        self.image_size = image_size
        self.patch = patch
        self.n_codes = n_codes
        self.grid = image_size // patch
        self.tokens_per_frame = self.grid * self.grid
        self.register_buffer("centroids", torch.zeros(n_codes, 3 * patch * patch))

    def codebook(self) -> Any:
        return self.centroids

    def _patches(self, frames: U8 | torch.Tensor) -> Any:
        """Patch vectors (N, tokens, 3 p p) of uint8 frames, or of (N, 3, S, S) floats in [0, 1]."""
        x = frames if isinstance(frames, torch.Tensor) else frames_to_tensor(frames, self.image_size)
        if x.shape[-1] != self.image_size:
            x = torch.nn.functional.interpolate(x.float(), size=(self.image_size,) * 2, mode="area")
        n, p, g = x.shape[0], self.patch, self.grid
        x = x.reshape(n, 3, g, p, g, p).permute(0, 2, 4, 1, 3, 5)  # N, gy, gx, C, p, p
        return x.reshape(n, g * g, 3 * p * p)

    def _assign(self, v: Any) -> Any:
        d = torch.cdist(v, self.centroids)  # (M, K)
        return d.argmin(dim=-1)

    @torch.no_grad()
    def fit(
        self, frames: U8 | torch.Tensor, *, iterations: int = 15, seed: int = 0, max_patches: int = 20_000
    ) -> float:
        """k-means on the patches of ``frames``; returns the final mean squared quantisation error."""
        g = torch.Generator().manual_seed(seed)
        v = self._patches(frames).reshape(-1, 3 * self.patch * self.patch)
        if len(v) > max_patches:
            v = v[torch.randperm(len(v), generator=g)[:max_patches]]
        if len(v) < self.n_codes:
            raise ConfigError(f"VQ: {len(v)} patches cannot fit {self.n_codes} codes (use fewer codes)")
        # k-means++ seeding
        c = torch.empty(self.n_codes, v.shape[1])
        c[0] = v[torch.randint(len(v), (1,), generator=g)]
        d2 = ((v - c[0]) ** 2).sum(-1)
        for i in range(1, self.n_codes):
            probs = d2 / d2.sum() if float(d2.sum()) > 0 else torch.full_like(d2, 1.0 / len(d2))
            c[i] = v[torch.multinomial(probs, 1, generator=g)]
            d2 = torch.minimum(d2, ((v - c[i]) ** 2).sum(-1))
        for _ in range(iterations):
            a = torch.cdist(v, c).argmin(-1)
            sums = torch.zeros_like(c).index_add_(0, a, v)
            counts = torch.bincount(a, minlength=self.n_codes).float()
            alive = counts > 0
            c[alive] = sums[alive] / counts[alive, None]
            # an empty cluster takes the worst-served patch, so every code stays in use
            for k in torch.nonzero(~alive).flatten().tolist():
                err = ((v - c[a]) ** 2).sum(-1)
                j = int(err.argmax())
                c[k] = v[j]
                a[j] = k
        self.centroids.copy_(c)
        a = torch.cdist(v, c).argmin(-1)
        return float(((v - c[a]) ** 2).mean())

    @torch.no_grad()
    def encode(self, frames: U8 | torch.Tensor) -> Any:
        v = self._patches(frames)
        n = v.shape[0]
        return self._assign(v.reshape(-1, v.shape[-1])).reshape(n, self.tokens_per_frame)

    @torch.no_grad()
    def decode_small(self, codes: Any) -> torch.Tensor:
        """Codes -> (N, 3, S, S) floats in [0, 1] at the VQ's own size."""
        codes = torch.as_tensor(codes, dtype=torch.long).reshape(-1, self.tokens_per_frame)
        n, p, g = codes.shape[0], self.patch, self.grid
        x = self.centroids[codes].reshape(n, g, g, 3, p, p).permute(0, 3, 1, 4, 2, 5)
        return x.reshape(n, 3, self.image_size, self.image_size)

    @torch.no_grad()
    def decode(self, codes: Any, size: int = 256) -> U8:
        return tensor_to_frames(self.decode_small(codes), size)

    @torch.no_grad()
    def round_trip(self, frames: U8 | torch.Tensor, times: int) -> torch.Tensor:
        """``times`` encode -> decode passes at the VQ's own size (the release's drift augmentation)."""
        x = frames if isinstance(frames, torch.Tensor) else frames_to_tensor(frames, self.image_size)
        for _ in range(times):
            x = self.decode_small(self.encode(x))
        return x


class ChameleonVQ:
    """The full preset's image tokenizer: ``transformers.ChameleonVQVAE`` (encoder + codebook)."""

    def __init__(self, vqmodel: Any, *, image_size: int = 448) -> None:
        self.vqmodel = vqmodel
        self.image_size = image_size
        n_down = 2 ** (len(vqmodel.config.channel_multiplier) - 1)
        if image_size % n_down:
            raise ConfigError(f"Chameleon VQ: image_size {image_size} is not a multiple of {n_down}")
        self.grid = image_size // n_down
        self.tokens_per_frame = self.grid * self.grid  # 448 -> 784, 400 -> 625
        self.n_codes = int(vqmodel.quantize.num_embeddings)

    def codebook(self) -> Any:
        return self.vqmodel.quantize.embedding.weight

    def encode(self, frames: U8) -> Any:
        x = frames_to_tensor(frames, self.image_size) * 2.0 - 1.0  # Chameleon's processor: [-1, 1]
        p = next(self.vqmodel.parameters())
        with torch.no_grad():
            out = self.vqmodel.encode(x.to(device=p.device, dtype=p.dtype), return_dict=True)
        return out.image_tokens.reshape(len(frames), -1)

    def decode(self, codes: Any, size: int = 256) -> U8:
        raise EnvironmentProblem(
            "the Chameleon VQGAN in transformers has no decoder, so imagined image tokens cannot be "
            "turned into pixels",
            hint="score the full preset's actions only (imagination off), or decode with Anole's own VQGAN",
        )
