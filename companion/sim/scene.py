"""The static ground scene: road network, buildings, parking lots, trees, ground control points,
and the big pre-rendered ground texture the renderer warps.

Texture mapping (BGR uint8, north up)::

    col = (east - e_min) / res,   row = (n_max - north) / res        (pixel centres at integers)
    [north, east, 1]ᵀ = A [col, row, 1]ᵀ,  A = [[0, -res, n_max], [res, 0, e_min], [0, 0, 1]]

Ground control points (GCPs) are 3 m checkerboard squares (black/white quadrants) whose saddle
point is exactly at the listed NED position: an image check can find them to sub-pixel accuracy.
Parking lots are dense fields of painted (flat) cars: the VisDrone-style ignored regions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["Road", "Layout", "GroundTexture", "build_layout", "render_texture"]

SHIFT = 4  # cv2 sub-pixel bits for drawing
GCP_SIZE_M = 3.0


@dataclass(frozen=True)
class Road:
    """A straight road: centre line through ``p0`` (north, east) along unit ``d``; ``lanes`` per
    direction of ``lane_w`` metres; right-hand traffic (lane k ≥ 0 of direction +d lies at
    lateral offset (k + 0.5)·lane_w to the right of +d, i.e. along r = (-d_e, d_n))."""

    p0: tuple[float, float]
    d: tuple[float, float]
    lanes: int = 1
    lane_w: float = 3.5

    @property
    def half_width(self) -> float:
        return self.lanes * self.lane_w

    def right(self) -> np.ndarray:
        return np.array([-self.d[1], self.d[0]])


@dataclass
class Layout:
    region: tuple[float, float, float, float]  # n_min, n_max, e_min, e_max
    roads: list[Road] = field(default_factory=list)
    buildings: list[np.ndarray] = field(default_factory=list)  # (4, 2) NE corners
    parking: list[np.ndarray] = field(default_factory=list)  # (4, 2) NE corners (ignored regions)
    trees: list[tuple[float, float, float]] = field(default_factory=list)  # n, e, radius
    gcps: list[tuple[float, float]] = field(default_factory=list)

    def distance_to_roads(self, pts: np.ndarray) -> np.ndarray:
        """(N,) distance from NE points (N, 2) to the nearest road edge (negative: on a road)."""
        pts = np.atleast_2d(pts)
        out = np.full(len(pts), np.inf)
        for r in self.roads:
            rel = pts - np.asarray(r.p0)
            lat = np.abs(rel @ r.right())
            out = np.minimum(out, lat - r.half_width)
        return out


def _rect(c: np.ndarray, length: float, width: float, ang: float) -> np.ndarray:
    """(4, 2) corners of a rectangle centred at c (north, east), long axis at angle ang from north."""
    d = np.array([math.cos(ang), math.sin(ang)])
    r = np.array([-d[1], d[0]])
    hl, hw = length / 2, width / 2
    return np.stack([c + hl * d + hw * r, c + hl * d - hw * r, c - hl * d - hw * r, c - hl * d + hw * r])


def build_layout(
    region: tuple[float, float, float, float], rng: np.random.Generator, highway_heading: float | None,
    path_ne: np.ndarray,
) -> Layout:
    """Random but plausible layout over region (n_min, n_max, e_min, e_max).

    highway_heading (rad): a 2×2-lane highway through the path's middle along that course;
    otherwise a rotated grid of two-lane streets (spacing 70–110 m) with one street near the path.
    path_ne (K, 2): the camera footprint centres, where GCPs are put.
    """
    n0, n1, e0, e1 = region
    lay = Layout(region=region)
    centre = np.array([(n0 + n1) / 2, (e0 + e1) / 2])
    mid = path_ne[len(path_ne) // 2]
    if highway_heading is not None:
        d = (math.cos(highway_heading), math.sin(highway_heading))
        r = np.array([-d[1], d[0]])
        lay.roads.append(Road(p0=tuple(mid + r * rng.uniform(-6, 6)), d=d, lanes=2, lane_w=3.6))
        ang = highway_heading + math.pi / 2
        spacing = rng.uniform(120, 180)
        dd = (math.cos(ang), math.sin(ang))
        for k in range(-4, 5):
            p = mid + np.array(d) * (k * spacing + rng.uniform(-20, 20))
            lay.roads.append(Road(p0=tuple(p), d=dd, lanes=1, lane_w=3.2))
    else:
        ang = rng.uniform(0, math.pi / 2)
        spacing = rng.uniform(70, 110)
        ext = max(n1 - n0, e1 - e0)
        nk = int(ext / spacing) + 2
        for a in (ang, ang + math.pi / 2):
            d = np.array([math.cos(a), math.sin(a)])
            r = np.array([-d[1], d[0]])
            off = rng.uniform(-spacing / 2, spacing / 2)
            # one street passes near the middle of the path so vehicles are in view
            base = mid + r * rng.uniform(-15, 15)
            for k in range(-nk, nk + 1):
                p = base + r * (k * spacing + (off if k else 0.0))
                if np.abs((p - centre) @ r) < ext:
                    lay.roads.append(Road(p0=tuple(p), d=tuple(d), lanes=1, lane_w=3.5))
    area = (n1 - n0) * (e1 - e0)
    # parking lots beside roads (ignored regions)
    for _ in range(max(2, int(area / 60000))):
        # beside a road near a random point of the footprint path, so lots are seen
        q = path_ne[int(rng.integers(len(path_ne)))]
        road = lay.roads[int(np.argmin([abs((q - np.asarray(r.p0)) @ r.right()) for r in lay.roads]))]
        s = (q - np.asarray(road.p0)) @ np.asarray(road.d) + rng.uniform(-60, 60)
        side = rng.choice([-1.0, 1.0])
        w, l = rng.uniform(18, 30), rng.uniform(25, 50)
        c = np.asarray(road.p0) + np.asarray(road.d) * s + road.right() * side * (road.half_width + 3 + w / 2)
        ang = math.atan2(road.d[1], road.d[0])
        poly = _rect(c, l, w, ang)
        lay.parking.append(poly)
    # buildings off the roads and lots
    n_build = int(area / 900)
    for _ in range(n_build * 3):
        if len(lay.buildings) >= n_build:
            break
        c = np.array([rng.uniform(n0, n1), rng.uniform(e0, e1)])
        l, w = rng.uniform(8, 30), rng.uniform(7, 18)
        if lay.distance_to_roads(c[None])[0] < max(l, w) / 2 + 3:
            continue
        if any(np.linalg.norm(c - p.mean(0)) < 35 for p in lay.parking):
            continue
        road = lay.roads[int(rng.integers(len(lay.roads)))]
        ang = math.atan2(road.d[1], road.d[0]) + rng.normal(0, 0.05)
        lay.buildings.append(_rect(c, l, w, ang))
    for _ in range(int(area / 400)):
        c = (rng.uniform(n0, n1), rng.uniform(e0, e1))
        if lay.distance_to_roads(np.array([c]))[0] > 3:
            lay.trees.append((c[0], c[1], rng.uniform(1.5, 4.0)))
    # GCPs along the footprint path, off the roads
    for k in range(0, len(path_ne), max(1, len(path_ne) // 6)):
        for _ in range(20):
            p = path_ne[k] + rng.uniform(-25, 25, 2)
            if lay.distance_to_roads(p[None])[0] > 3:
                lay.gcps.append((float(p[0]), float(p[1])))
                break
    return lay


@dataclass
class GroundTexture:
    image: np.ndarray  # (H, W, 3) uint8 BGR
    n_max: float
    e_min: float
    res: float  # metres per texture pixel

    @property
    def A(self) -> np.ndarray:
        """Texture pixel (col, row, 1) → world (north, east, 1)."""
        return np.array([[0.0, -self.res, self.n_max], [self.res, 0.0, self.e_min], [0.0, 0.0, 1.0]])

    def to_px(self, ne: np.ndarray) -> np.ndarray:
        ne = np.atleast_2d(ne)
        return np.stack([(ne[:, 1] - self.e_min) / self.res, (self.n_max - ne[:, 0]) / self.res], axis=1)


def _poly(img, pts_px, color):
    cv2.fillConvexPoly(img, np.round(pts_px * (1 << SHIFT)).astype(np.int32), color, cv2.LINE_AA, SHIFT)


def render_texture(lay: Layout, res: float, rng: np.random.Generator, max_px: int = 5200,
                   contrast: float = 1.0) -> GroundTexture:
    """Draw the layout into a texture of ``res`` m/px (coarsened so no side exceeds max_px);
    ``contrast`` < 1 pulls every pixel towards the mean colour (low-texture ground, RenderSpec)."""
    n0, n1, e0, e1 = lay.region
    res = max(res, (n1 - n0) / max_px, (e1 - e0) / max_px)
    H = int(math.ceil((n1 - n0) / res)) + 1
    W = int(math.ceil((e1 - e0) / res)) + 1
    tex = GroundTexture(image=np.empty((H, W, 3), np.uint8), n_max=n1, e_min=e0, res=res)
    # 1. fields: random patches at 4 m, a palette of greens/browns, crop-row stripes
    cell = max(1, int(round(4.0 / res)))
    hc, wc = H // cell + 2, W // cell + 2
    palette = np.array(
        [[60, 120, 80], [50, 100, 70], [70, 140, 110], [80, 120, 140], [60, 95, 120], [90, 150, 130], [70, 110, 100]],
        np.float32,
    )
    field_id = np.zeros((hc, wc), np.int32)
    for _ in range(int(hc * wc / 150) + 8):
        y, x = rng.integers(0, hc), rng.integers(0, wc)
        h, w = rng.integers(5, 40), rng.integers(5, 40)
        field_id[max(0, y - h):y + h, max(0, x - w):x + w] = rng.integers(len(palette))
    coarse = palette[field_id]
    coarse *= rng.uniform(0.85, 1.15, (hc, wc, 1)).astype(np.float32)
    base = cv2.resize(coarse, (wc * cell, hc * cell), interpolation=cv2.INTER_NEAREST)[:H, :W]
    # multi-octave luminance noise (texture for features and the motion detector)
    lum = np.zeros((H, W), np.float32)
    for scale, amp in ((32.0, 0.10), (8.0, 0.08), (2.0, 0.06)):
        s = max(1, int(scale / res / 4))
        small = rng.normal(0, 1, (H // s + 2, W // s + 2)).astype(np.float32)
        lum += amp * cv2.resize(small, (W + 2 * s, H + 2 * s), interpolation=cv2.INTER_LINEAR)[s:s + H, s:s + W]
    lum += 0.05 * rng.normal(0, 1, (H, W)).astype(np.float32)
    img = np.clip(base * (1.0 + lum[..., None]), 0, 255).astype(np.uint8)
    # 2. trees
    for n, e, r in lay.trees:
        c = tex.to_px(np.array([n, e]))[0]
        g = int(rng.integers(35, 70))
        cv2.circle(img, tuple(np.round(c * 16).astype(int)), int(r / res * 16), (30, g, 25), -1, cv2.LINE_AA, SHIFT)
    # 3. roads: asphalt, edge lines, dashed centre / lane lines
    for road in lay.roads:
        d, rt = np.asarray(road.d), road.right()
        L = 3 * max(n1 - n0, e1 - e0)
        p0 = np.asarray(road.p0)
        a, b = p0 - d * L, p0 + d * L
        hw = road.half_width
        _poly(img, tex.to_px(np.stack([a + rt * hw, b + rt * hw, b - rt * hw, a - rt * hw])), (88, 90, 92))
        for off in (hw - 0.3, -(hw - 0.3)):
            _poly(img, tex.to_px(np.stack([a + rt * (off + 0.08), b + rt * (off + 0.08), b + rt * (off - 0.08), a + rt * (off - 0.08)])), (220, 220, 220))
        offs = [0.0] + [k * road.lane_w * s for k in range(1, road.lanes) for s in (1, -1)]
        s0 = -L
        while s0 < L:
            for off in offs:
                q0, q1 = p0 + d * s0 + rt * off, p0 + d * (s0 + 3.0) + rt * off
                _poly(img, tex.to_px(np.stack([q0 + rt * 0.07, q1 + rt * 0.07, q1 - rt * 0.07, q0 - rt * 0.07])), (230, 230, 230))
            s0 += 9.0
    # 4. parking lots: asphalt, bay lines, painted flat cars (dense: ignored regions)
    colors = [(40, 40, 180), (200, 200, 200), (30, 30, 30), (160, 90, 40), (60, 160, 200), (120, 120, 120)]
    for poly in lay.parking:
        _poly(img, tex.to_px(poly), (95, 97, 99))
        u = (poly[1] - poly[0]) / np.linalg.norm(poly[1] - poly[0])
        v = (poly[3] - poly[0]) / np.linalg.norm(poly[3] - poly[0])
        lu, lv = np.linalg.norm(poly[1] - poly[0]), np.linalg.norm(poly[3] - poly[0])
        for i in np.arange(1.0, lu - 1.0, 2.6):
            for j in (2.5, lv - 2.5):
                if rng.random() < 0.8:
                    c = poly[0] + u * (i + 1.3) + v * j
                    _poly(img, tex.to_px(_rect(c, 1.8, 4.2, math.atan2(v[1], v[0]))), colors[int(rng.integers(len(colors)))])
    # 5. buildings: shadow, roof, ridge
    for poly in lay.buildings:
        shadow = poly + np.array([-2.5, 2.0])
        _poly(img, tex.to_px(shadow), (35, 40, 40))
        g = int(rng.integers(90, 190))
        roof = (g - int(rng.integers(0, 40)), g, g + int(rng.integers(0, 40)))
        _poly(img, tex.to_px(poly), roof)
        m = poly.mean(0)
        _poly(img, tex.to_px(m + 0.6 * (poly - m)), tuple(int(0.8 * x) for x in roof))
    # 6. GCPs: black/white quadrants, saddle exactly at the point
    for n, e in lay.gcps:
        c = np.array([n, e])
        h = GCP_SIZE_M / 2
        q = [np.array(v) for v in ((1, 0), (0, 1))]
        _poly(img, tex.to_px(np.stack([c + (h + 0.5) * (q[0] + q[1]), c + (h + 0.5) * (q[0] - q[1]), c - (h + 0.5) * (q[0] + q[1]), c - (h + 0.5) * (q[0] - q[1])])), (128, 128, 128))
        for sn, se, col in ((1, 1, 250), (-1, -1, 250), (1, -1, 10), (-1, 1, 10)):
            a = c + np.array([sn * h, 0.0])
            b = c + np.array([sn * h, se * h])
            dd = c + np.array([0.0, se * h])
            _poly(img, tex.to_px(np.stack([c, a, b, dd])), (col, col, col))
    if contrast < 1.0:
        mean = img.reshape(-1, 3).mean(0)
        img = np.clip(mean + contrast * (img.astype(np.float32) - mean), 0, 255).astype(np.uint8)
    tex.image = img
    return tex
