"""A top view of an AUV scene as an RGB array: the pool, its obstacles, the target with its
capture circle, the vehicle's hull and its sensor rays."""

from __future__ import annotations

import numpy as np

WATER = (18, 54, 92)
WALL = (220, 220, 220)
OBSTACLE = (120, 120, 120)
TARGET = (214, 39, 40)
CAPTURE = (255, 160, 160)
VEHICLE = (255, 200, 40)
RAY = (120, 230, 120)


class _Canvas:
    def __init__(self, size: int, pool: float):
        self.image = np.empty((size, size, 3), dtype=np.uint8)
        self.image[:] = WATER
        self.scale = (size - 1) / pool
        self.half = pool / 2
        ys, xs = np.mgrid[0:size, 0:size]
        # Pixel centres in pool coordinates: x to the right, y up.
        self.x = xs / self.scale - self.half
        self.y = self.half - ys / self.scale

    def disk(self, cx, cy, r, colour):
        self.image[(self.x - cx) ** 2 + (self.y - cy) ** 2 <= r * r] = colour

    def ring(self, cx, cy, r, width, colour):
        d = np.sqrt((self.x - cx) ** 2 + (self.y - cy) ** 2)
        self.image[np.abs(d - r) <= width / 2] = colour

    def segment(self, a, b, r, colour):
        (ax, ay), (bx, by) = a, b
        dx, dy = bx - ax, by - ay
        t = ((self.x - ax) * dx + (self.y - ay) * dy) / max(dx * dx + dy * dy, 1e-12)
        t = np.clip(t, 0.0, 1.0)
        self.image[(self.x - ax - t * dx) ** 2 + (self.y - ay - t * dy) ** 2 <= r * r] = colour


def top_view(state: dict, size: int = 400) -> np.ndarray:
    """The frame of ``AuvEnv.render_state()``: ``size`` x ``size`` x 3, uint8."""
    pool = float(state["pool_size"])
    c = _Canvas(size, pool)
    border = 2 / c.scale
    c.image[np.abs(c.x) >= c.half - border] = WALL
    c.image[np.abs(c.y) >= c.half - border] = WALL
    for ox, oy, r in state["obstacles"]:
        c.disk(ox, oy, r, OBSTACLE)
    tx, ty = state["target"]
    c.ring(tx, ty, state["capture_distance"], 1.5 / c.scale, CAPTURE)
    c.disk(tx, ty, 0.3, TARGET)
    vx, vy, heading = state["vehicle"]
    half_angle, reach = state["sensor"]
    rays = state["rays"]
    for i, fraction in enumerate(rays):
        # From the leftmost (+half angle) to the rightmost ray.
        angle = heading + np.radians(half_angle) * (1 - 2 * i / max(len(rays) - 1, 1))
        end = (vx + np.cos(angle) * fraction * reach, vy + np.sin(angle) * fraction * reach)
        c.segment((vx, vy), end, 0.6 / c.scale, RAY)
    h = state["half_length"]
    bow = (vx + np.cos(heading) * h, vy + np.sin(heading) * h)
    stern = (vx - np.cos(heading) * h, vy - np.sin(heading) * h)
    c.segment(stern, bow, max(state["hull_radius"], 1.5 / c.scale), VEHICLE)
    c.disk(*bow, max(state["hull_radius"] * 0.6, 1.0 / c.scale), TARGET)
    return c.image
