"""Egocentric ray caster: one ray per image column against every wall segment, vectorised in numpy.

Conventions: world x/y in metres, yaw in radians counter-clockwise from +x; the camera looks along
yaw from ``cam_height_m`` above the floor with zero pitch, so the horizon is the middle row. Column 0
is the left edge, hence turning left (yaw up) moves the scene to the right in the image.

Each column keeps two hits: the nearest segment, and the nearest one *taller* than it (so a bench in
front of a wall shows the wall above it). The floor is a world-fixed checkerboard whose contrast fades
with distance, the sky a static vertical gradient; walls carry 1 m panels, so motion is
visible in every frame.

Every pixel is the same on every machine: the per-camera tables and the per-frame ray directions use
``portable_math`` (IEEE basic operations only, never numpy's or libm's CPU-dispatched sin/cos/atan),
the ray casting is plain float arithmetic and comparisons, and the fisheye resampling is integer
fixed-point bilinear interpolation (a SIMD or IPP build of ``cv2.remap`` may round differently).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import NDArray

from lcvn_bench import portable_math as pm
from lcvn_bench.demo.world import FLOOR_RGB, SKY_HORIZON_RGB, SKY_TOP_RGB, World


@dataclass(frozen=True)
class CameraConfig:
    """A pinhole camera (``fisheye=True``: an equidistant fisheye resampled from a wide pinhole)."""

    width: int
    height: int
    hfov_deg: float = 90.0
    cam_height_m: float = 0.6
    fisheye: bool = False
    fisheye_fov_deg: float = 120.0  # full field of view across the fisheye circle


#: Sub-pixel steps of the fisheye resampling: bilinear weights in 1/16 pixel per axis, so the
#: 4 weights of an output value sum to 256 and the weighted sum of uint8 values fits uint16.
_SUBPIXEL = 16


def _pack(rgb: NDArray[np.uint8]) -> NDArray[np.uint32]:
    """(..., 3) uint8 -> (...) uint32 whose little-endian bytes are R, G, B, 0."""
    out = np.zeros((*rgb.shape[:-1], 4), np.uint8)
    out[..., :3] = rgb
    return out.view("<u4").reshape(rgb.shape[:-1])


class Renderer:
    """Renders RGB uint8 frames of one world for one camera; per-camera tables are computed once."""

    def __init__(self, world: World, camera: CameraConfig) -> None:
        self.world = world
        self.camera = camera
        if camera.fisheye:
            side = max(camera.width, camera.height)
            self._inner = Renderer(
                world,
                CameraConfig(side, side, hfov_deg=camera.fisheye_fov_deg, cam_height_m=camera.cam_height_m),
            )
        else:
            self._inner = self
        seg = world.segments
        self._a = seg[:, :2].astype(np.float64)
        self._e = (seg[:, 2:] - seg[:, :2]).astype(np.float64)
        self._len = pm.hypot(self._e[:, 0], self._e[:, 1])
        # Shade by facing: faces along x are lit fully, faces along y a little darker (keeps hue).
        along_x = np.abs(self._e[:, 0]) > np.abs(self._e[:, 1])
        self._face_shade = np.where(along_x, 1.0, 0.84)
        self._rgb = world.rgb.astype(np.float32)
        self._height = world.height_m.astype(np.float64)
        self._is_wall = world.is_wall
        self._ends = seg.reshape(-1, 2, 2)
        self._a32 = self._a.astype(np.float32)
        self._e32 = self._e.astype(np.float32)

    # ---- per-camera tables -------------------------------------------------------------------
    @cached_property
    def _focal(self) -> float:
        return (self.camera.width / 2) / float(pm.tan(pm.radians(self.camera.hfov_deg) / 2))

    @cached_property
    def _col_angle(self) -> NDArray[np.float64]:
        c = np.arange(self.camera.width) + 0.5
        return pm.arctan((self.camera.width / 2 - c) / self._focal)

    @cached_property
    def _cos_a(self) -> NDArray[np.float64]:
        return pm.cos(self._col_angle)

    @cached_property
    def _rows(self) -> NDArray[np.float64]:
        rows: NDArray[np.float64] = (np.arange(self.camera.height, dtype=np.float64) + 0.5)[:, None]
        return rows

    @cached_property
    def _rows16(self) -> NDArray[np.int16]:
        return np.arange(self.camera.height, dtype=np.int16)[:, None]

    @cached_property
    def _background(self) -> NDArray[np.uint8]:
        """Sky gradient over the top half (static: the camera never pitches)."""
        h, w = self.camera.height, self.camera.width
        img = np.zeros((h, w, 3), np.uint8)
        top = h // 2
        s = np.linspace(0.0, 1.0, max(top, 1))[:, None]
        sky = (1 - s) * np.asarray(SKY_TOP_RGB, float) + s * np.asarray(SKY_HORIZON_RGB, float)
        img[:top] = np.round(sky).astype(np.uint8)[:, None, :]
        return img

    @cached_property
    def _background32(self) -> NDArray[np.uint32]:
        return _pack(self._background)

    @cached_property
    def _floor_tables(self) -> tuple[NDArray[np.float32], NDArray[np.int32], NDArray[np.uint32]]:
        """Per floor pixel: distance along its ray, a haze level; and the (levels, 2) colour table."""
        h = self.camera.height
        r = np.arange(h // 2, h) + 0.5 - h / 2  # pixels below the horizon
        z = self.camera.cam_height_m * self._focal / r  # perpendicular distance of that floor row
        dist = (z[:, None] / self._cos_a[None, :]).astype(np.float32)
        levels = 8
        # Far tiles fade towards their mean (less aliasing), keeping the floor's hue and darkness.
        fade = np.clip(pm.log1p(dist / 4.0) / pm.log1p(60.0 / 4.0), 0, 1)
        level = np.minimum((fade * levels).astype(np.intp), levels - 1)
        base = np.asarray(FLOOR_RGB, float)
        tiles = np.stack([base, base * 1.25])
        mix = (np.arange(levels) / (levels - 1))[:, None, None] * 0.8
        lut = (1 - mix) * tiles[None] + mix * tiles.mean(axis=0)
        return dist, (level * 2).astype(np.int32), _pack(np.round(lut.reshape(-1, 3)).astype(np.uint8))

    @cached_property
    def _fisheye_tables(
        self,
    ) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.uint16], NDArray[np.float32]]:
        """Bilinear resampling of the inner pinhole frame in integers, for the output bytes inside the
        fisheye circle (the rest stays black): their flat indices; per byte the flat indices of its 4
        source neighbours' same channel and their weights in 1/256 (1/16 pixel steps; a neighbour
        outside the source weighs 0, as cv2.remap's constant border); the vignette."""
        cam = self.camera
        side = self._inner.camera.width
        f_src = (side / 2) / float(pm.tan(pm.radians(cam.fisheye_fov_deg) / 2))
        yy, xx = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float64)
        dx, dy = (xx + 0.5 - cam.width / 2).ravel(), (yy + 0.5 - cam.height / 2).ravel()
        radius = min(cam.width, cam.height) / 2
        rho = pm.hypot(dx, dy) / radius
        theta = np.minimum(rho, 1.0) * pm.radians(cam.fisheye_fov_deg) / 2
        scale = np.where(rho > 1e-9, f_src * pm.tan(theta) / np.maximum(rho * radius, 1e-9), 0.0)
        inside = np.flatnonzero(rho <= 1.0)
        # Source coordinates in 1/16 pixel, split into the integer pixel and the fraction.
        sx = np.rint((side / 2 + dx[inside] * scale[inside] - 0.5) * _SUBPIXEL).astype(np.int64)
        sy = np.rint((side / 2 + dy[inside] * scale[inside] - 0.5) * _SUBPIXEL).astype(np.int64)
        ix, fx = sx // _SUBPIXEL, sx % _SUBPIXEL
        iy, fy = sy // _SUBPIXEL, sy % _SUBPIXEL
        channel = np.arange(3)
        src_idx, weights = [], []
        for oy, wy in ((0, _SUBPIXEL - fy), (1, fy)):
            for ox, wx in ((0, _SUBPIXEL - fx), (1, fx)):
                row, col = iy + oy, ix + ox
                ok = (row >= 0) & (row < side) & (col >= 0) & (col < side)
                pix = np.where(ok, row * side + col, 0)
                src_idx.append((pix[:, None] * 3 + channel).ravel())
                weights.append(np.repeat(np.where(ok, wy * wx, 0), 3).astype(np.uint16))
        out_idx = (inside[:, None] * 3 + channel).ravel()
        vignette = np.repeat(1.0 - 0.4 * (rho[inside] * rho[inside]), 3).astype(np.float32)
        return out_idx, np.stack(src_idx).astype(np.intp), np.stack(weights), vignette

    def _fisheye(self, src: NDArray[np.uint8]) -> NDArray[np.uint8]:
        cam = self.camera
        out_idx, src_idx, weights, vignette = self._fisheye_tables
        flat = src.reshape(-1)
        # uint16 is exact: 4 weights summing to 256 times values <= 255, plus 128, stay below 2**16.
        acc = np.take(flat, src_idx[0]) * weights[0]
        for k in range(1, 4):
            acc += np.take(flat, src_idx[k]) * weights[k]
        warped = (acc + _SUBPIXEL * _SUBPIXEL // 2) >> 8
        out = np.zeros(cam.height * cam.width * 3, np.uint8)
        # A float32 product truncated to uint8: one IEEE multiply per value, the same everywhere.
        out[out_idx] = (warped * vignette).astype(np.uint8)
        return out.reshape(cam.height, cam.width, 3)

    # ---- rendering ---------------------------------------------------------------------------
    @cached_property
    def _half_fov_tan(self) -> float:
        return float(pm.tan(pm.radians(self.camera.hfov_deg) / 2)) * 1.02

    def _visible(self, x: float, y: float, yaw: float) -> NDArray[np.intp]:
        """Segments that may cross the view cone: both ends outside one cone side means invisible."""
        s, c = (float(v) for v in pm.sin_cos(yaw))
        px = self._ends[:, :, 0] - x
        py = self._ends[:, :, 1] - y
        fwd = px * c + py * s
        left = -px * s + py * c
        k = self._half_fov_tan
        out_left = (fwd * k - left < 0).all(axis=1)
        out_right = (fwd * k + left < 0).all(axis=1)
        return np.flatnonzero(~(out_left | out_right))

    def render(self, x: float, y: float, yaw: float) -> NDArray[np.uint8]:
        """One RGB uint8 frame (height, width, 3) seen from pose (x, y, yaw)."""
        if self.camera.fisheye:
            return self._fisheye(self._inner.render(x, y, yaw))
        cam = self.camera
        h, w = cam.height, cam.width
        # Compose in packed 0x00BBGGRR uint32 pixels: one pass per layer instead of three.
        img = self._background32.copy()
        theta = yaw + self._col_angle
        dy, dx = pm.sin_cos(theta)
        # Floor: world-fixed checkerboard of 1 m tiles (offset keeps coordinates positive, so
        # truncation is floor).
        dist, level, lut = self._floor_tables
        wx = (dist * dx.astype(np.float32)[None, :]) + np.float32(x + 4096.0)
        wy = (dist * dy.astype(np.float32)[None, :]) + np.float32(y + 4096.0)
        tile = (wx.astype(np.int32) + wy.astype(np.int32)) & 1
        tile += level
        img[h // 2 :] = lut[tile]
        vis = self._visible(x, y, yaw)
        if len(vis):
            self._draw_walls(img, vis, x, y, dx, dy)
        # cvtColor unpacks 4 -> 3 channels ~50x faster than a strided numpy copy (bytes moved, no
        # arithmetic: the same on every CPU).
        return np.asarray(cv2.cvtColor(img.view(np.uint8).reshape(h, w, 4), cv2.COLOR_RGBA2RGB), np.uint8)

    def _draw_walls(
        self,
        img: NDArray[np.uint32],
        vis: NDArray[np.intp],
        x: float,
        y: float,
        dx: NDArray[np.float64],
        dy: NDArray[np.float64],
    ) -> None:
        cam = self.camera
        h, w = cam.height, cam.width
        # Ray / segment intersection for all columns x visible segments, in float32 (half the
        # memory traffic; millimetre precision at a few hundred metres is plenty for pixels).
        a, e = self._a32[vis], self._e32[vis]
        height = self._height[vis]
        ax, ay = a[:, 0] - np.float32(x), a[:, 1] - np.float32(y)
        ex, ey = e[:, 0], e[:, 1]
        cx, cy = dx.astype(np.float32)[:, None], dy.astype(np.float32)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.float32(1.0) / (cx * ey - cy * ex)
            t = (ax * ey - ay * ex)[None, :] * inv
            u = (ax[None, :] * cy - ay[None, :] * cx) * inv
            t[~((t > 1e-3) & (u >= 0.0) & (u <= 1.0))] = np.inf  # NaN fails every test too
        cols = np.arange(w)
        idx1 = np.argmin(t, axis=1)
        t1 = t[cols, idx1].astype(np.float64)
        h1 = height[idx1]
        # Second layer: the nearest taller segment, only needed where something taller exists.
        idx2 = np.zeros(w, np.intp)
        t2 = np.full(w, np.inf)
        sub = np.flatnonzero(np.isfinite(t1) & (h1 < height.max() - 1e-6))
        if len(sub):
            ts = np.where(height[None, :] > h1[sub, None] + 1e-6, t[sub], np.float32(np.inf))
            idx2[sub] = np.argmin(ts, axis=1)
            t2[sub] = ts[np.arange(len(sub)), idx2[sub]]
        cos_a = self._cos_a
        for local, tt in ((idx2, t2), (idx1, t1)):
            hit = np.isfinite(tt)
            if not hit.any():
                continue
            idx = vis[local]
            uu = u[cols, local].astype(np.float64)
            z = np.where(hit, tt * cos_a, 1.0)
            scale = self._focal / np.maximum(z, 1e-3)
            # Row r (centre r + 0.5) is covered when top <= r + 0.5 < bottom.
            top = h / 2 - (self._height[idx] - cam.cam_height_m) * scale
            bottom = h / 2 + cam.cam_height_m * scale
            r_lo = np.clip(np.ceil(top - 0.5), 0, h).astype(np.int16)
            r_hi = np.where(hit, np.clip(np.ceil(bottom - 0.5), 0, h), 0).astype(np.int16)
            mask = (self._rows16 >= r_lo[None, :]) & (self._rows16 < r_hi[None, :])
            # 1 m panels with a dark seam on walls; distance dims everything a little.
            along = uu * self._len[idx]
            wall = self._is_wall[idx]
            seam = np.where(wall & ((along % 1.0) < 0.06), 0.72, 1.0)
            panel = np.where(wall & ((np.floor(along) % 2) == 1), 0.93, 1.0)
            shade = self._face_shade[idx] * seam * panel / (1.0 + z / 80.0)
            colour = np.clip(self._rgb[idx] * shade[:, None], 0, 255).astype(np.uint32)
            packed = colour[:, 0] | (colour[:, 1] << 8) | (colour[:, 2] << 16)
            np.copyto(img, packed[None, :], where=mask)


def render(
    world: World, pose: tuple[float, float, float], width: int, height: int, fov_deg: float = 90.0
) -> NDArray[np.uint8]:
    """Convenience: one frame from ``pose`` = (x, y, yaw) with a fresh pinhole renderer."""
    return Renderer(world, CameraConfig(width, height, hfov_deg=fov_deg)).render(*pose)
