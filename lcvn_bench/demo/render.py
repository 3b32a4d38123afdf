"""Egocentric ray caster: one ray per image column against every wall segment, vectorised in numpy.

Conventions: world x/y in metres, yaw in radians counter-clockwise from +x; the camera looks along
yaw from ``cam_height_m`` above the floor with zero pitch, so the horizon is the middle row. Column 0
is the left edge, hence turning left (yaw up) moves the scene to the right in the image.

Each column keeps two hits: the nearest segment, and the nearest one *taller* than it (so a bench in
front of a wall shows the wall above it). The floor is a world-fixed checkerboard that fades to a
haze colour with distance, the sky a static vertical gradient; walls carry 1 m panels, so motion is
visible in every frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import NDArray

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


class Renderer:
    """Renders RGB uint8 frames of one world for one camera; per-camera tables are computed once."""

    def __init__(self, world: World, camera: CameraConfig) -> None:
        self.world = world
        self.camera = camera
        if camera.fisheye:
            side = max(camera.width, camera.height)
            self._inner = Renderer(
                world, CameraConfig(side, side, hfov_deg=camera.fisheye_fov_deg, cam_height_m=camera.cam_height_m)
            )
        else:
            self._inner = self
        seg = world.segments
        self._a = seg[:, :2].astype(np.float64)
        self._e = (seg[:, 2:] - seg[:, :2]).astype(np.float64)
        self._len = np.hypot(self._e[:, 0], self._e[:, 1])
        # Shade by facing: faces along x are lit fully, faces along y a little darker (keeps hue).
        along_x = np.abs(self._e[:, 0]) > np.abs(self._e[:, 1])
        self._face_shade = np.where(along_x, 1.0, 0.84)
        self._rgb = world.rgb.astype(np.float32)
        self._height = world.height_m.astype(np.float64)
        self._is_wall = world.is_wall

    # ---- per-camera tables -------------------------------------------------------------------
    @cached_property
    def _focal(self) -> float:
        return (self.camera.width / 2) / math.tan(math.radians(self.camera.hfov_deg) / 2)

    @cached_property
    def _col_angle(self) -> NDArray[np.float64]:
        c = np.arange(self.camera.width) + 0.5
        return np.arctan((self.camera.width / 2 - c) / self._focal)

    @cached_property
    def _rows(self) -> NDArray[np.float64]:
        return (np.arange(self.camera.height) + 0.5)[:, None]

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
    def _floor_tables(self) -> tuple[NDArray[np.float32], NDArray[np.intp], NDArray[np.uint8]]:
        """Per floor pixel: distance along its ray, a haze level; and the (levels, 2) colour table."""
        h = self.camera.height
        r = np.arange(h // 2, h) + 0.5 - h / 2  # pixels below the horizon
        z = self.camera.cam_height_m * self._focal / r  # perpendicular distance of that floor row
        dist = (z[:, None] / np.cos(self._col_angle)[None, :]).astype(np.float32)
        levels = 8
        haze = np.clip(np.log1p(dist / 4.0) / np.log1p(60.0 / 4.0), 0, 1)
        level = np.minimum((haze * levels).astype(np.intp), levels - 1)
        base = np.asarray(FLOOR_RGB, float)
        tiles = np.stack([base, base * 1.22])
        mix = (np.arange(levels) / (levels - 1))[:, None, None] * 0.75
        lut = (1 - mix) * tiles[None] + mix * np.asarray(SKY_HORIZON_RGB, float) * 0.62
        return dist, level * 2, np.round(lut.reshape(-1, 3)).astype(np.uint8)

    @cached_property
    def _fisheye_maps(self) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
        cam = self.camera
        side = self._inner.camera.width
        f_src = (side / 2) / math.tan(math.radians(cam.fisheye_fov_deg) / 2)
        yy, xx = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float64)
        dx, dy = xx + 0.5 - cam.width / 2, yy + 0.5 - cam.height / 2
        radius = min(cam.width, cam.height) / 2
        rho = np.hypot(dx, dy) / radius
        theta = np.minimum(rho, 1.0) * math.radians(cam.fisheye_fov_deg) / 2
        scale = np.where(rho > 1e-9, f_src * np.tan(theta) / np.maximum(rho * radius, 1e-9), 0.0)
        map_x = (side / 2 + dx * scale - 0.5).astype(np.float32)
        map_y = (side / 2 + dy * scale - 0.5).astype(np.float32)
        vignette = np.where(rho <= 1.0, 1.0 - 0.4 * rho**2, 0.0).astype(np.float32)[..., None]
        return map_x, map_y, vignette

    # ---- rendering ---------------------------------------------------------------------------
    def render(self, x: float, y: float, yaw: float) -> NDArray[np.uint8]:
        """One RGB uint8 frame (height, width, 3) seen from pose (x, y, yaw)."""
        if self.camera.fisheye:
            src = self._inner.render(x, y, yaw)
            map_x, map_y, vignette = self._fisheye_maps
            warped = cv2.remap(src, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            return (warped * vignette).astype(np.uint8)
        cam = self.camera
        h, w = cam.height, cam.width
        img = self._background.copy()
        theta = yaw + self._col_angle
        dx, dy = np.cos(theta), np.sin(theta)
        # Floor: world-fixed checkerboard of 1 m tiles.
        dist, level, lut = self._floor_tables
        wx = np.float32(x) + dist * dx.astype(np.float32)[None, :]
        wy = np.float32(y) + dist * dy.astype(np.float32)[None, :]
        tile = (np.floor(wx).astype(np.int32) + np.floor(wy).astype(np.int32)) & 1
        img[h // 2 :] = lut[level + tile]
        # Ray / segment intersection for all columns x all segments.
        ax, ay = self._a[:, 0] - x, self._a[:, 1] - y
        ex, ey = self._e[:, 0], self._e[:, 1]
        denom = dx[:, None] * ey[None, :] - dy[:, None] * ex[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / denom
            t = (ax * ey - ay * ex)[None, :] * inv
            u = (ax[None, :] * dy[:, None] - ay[None, :] * dx[:, None]) * inv
        valid = (t > 1e-3) & (u >= 0.0) & (u <= 1.0) & np.isfinite(t)
        t = np.where(valid, t, np.inf)
        cols = np.arange(w)
        idx1 = np.argmin(t, axis=1)
        t1 = t[cols, idx1]
        h1 = self._height[idx1]
        t2 = np.where(self._height[None, :] > h1[:, None] + 1e-6, t, np.inf)
        idx2 = np.argmin(t2, axis=1)
        cos_a = np.cos(self._col_angle)
        for idx, tt, uu in ((idx2, t2[cols, idx2], u[cols, idx2]), (idx1, t1, u[cols, idx1])):
            hit = np.isfinite(tt)
            if not hit.any():
                continue
            z = np.where(hit, tt * cos_a, 1.0)
            scale = self._focal / np.maximum(z, 1e-3)
            top = h / 2 - (self._height[idx] - cam.cam_height_m) * scale
            bottom = h / 2 + cam.cam_height_m * scale
            mask = (self._rows >= top[None, :]) & (self._rows < bottom[None, :]) & hit[None, :]
            # 1 m panels with a dark seam on walls; distance dims everything a little.
            along = uu * self._len[idx]
            seam = np.where(self._is_wall[idx], np.where((along % 1.0) < 0.06, 0.72, 1.0), 1.0)
            panel = np.where(self._is_wall[idx] & ((np.floor(along) % 2) == 1), 0.93, 1.0)
            shade = self._face_shade[idx] * seam * panel / (1.0 + z / 80.0)
            colour = np.clip(self._rgb[idx] * shade[:, None], 0, 255).astype(np.uint8)
            np.copyto(img, np.broadcast_to(colour[None, :, :], img.shape), where=mask[..., None])
        return img


def render(world: World, pose: tuple[float, float, float], width: int, height: int, fov_deg: float = 90.0) -> NDArray[np.uint8]:
    """Convenience: one frame from ``pose`` = (x, y, yaw) with a fresh pinhole renderer."""
    return Renderer(world, CameraConfig(width, height, hfov_deg=fov_deg)).render(*pose)
