"""RGB-D rendering of a 2.5D height field by ray casting, from any pinhole camera pose.

The world is a :class:`~bt_insert.sim.heightfield.HeightField`: flat pieces (table,
plate top, hole floors, internal features) joined by vertical walls, which are the
discontinuities of the field. A ray hits the first point where it is at or below the
surface; when that happens between two samples across a discontinuity, the hit is on a
wall, which is how angled views show the inside of holes.

Ray casting, per ray, vectorised over all rays of an image:

1. The ray is clipped to the slab ``z_range`` of the field.
2. *Coarse march* outside the field's detail regions. Each detail region is treated as a
   solid block up to its ``zmax``, so the coarse field is made of large flat pieces. A ray
   steps to where it would meet the plane of the surface under it ("plane jump"), but
   never more than ``coarse_step_mm`` horizontally, so no coarse object wider than that is
   skipped. A flat surface is found exactly in two samples.
3. When a step ends below the surface, bisection between the last two samples finds the
   crossing; equal heights on both sides mean a top face, a step up means a wall.
4. If the crossing is a detail block, a *fine march* continues inside that region on a
   cached grid sampling of the field (``grid_resolution_mm``), with horizontal steps of
   about half a pixel footprint, until it hits or leaves the region.

Depth is the hit's z along the optical axis: rays are built with a camera-frame z
component of 1, so the ray parameter is the depth itself.

Shading is Lambertian with ambient light. Materials come from the labels; surfaces inside
a hole darken with their depth below the hole's rim (ambient occlusion of a cavity), so
internal features such as the USB-A tongue stand out from the floor even top-down.

Ground-truth labels follow :func:`HeightField.label`; a wall takes the label of its
lower side when that side is inside a hole (hole walls belong to the hole), otherwise
the label of its upper side (the plate's outer wall belongs to the plate).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bt_insert.cell import CameraIntrinsics
from bt_insert.errors import InputError
from bt_insert.geometry import check_transform
from bt_insert.sim.heightfield import (
    LABEL_CLUTTER,
    LABEL_HOLE_BASE,
    LABEL_PEG,
    LABEL_PLATE,
    LABEL_TABLE,
    DetailRegion,
    HeightField,
)
from bt_insert.sim.noise import NoiseProfile

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

LABEL_NONE = -1
"""Label of pixels whose ray hits nothing (looking above the horizon)."""

_ON_SURFACE_MM = 1e-6
"""A ray this close above the surface counts as touching it (rounding of plane jumps)."""
_WALL_STEP_MM = 1e-2
"""Height difference across a converged bracket that makes the hit a wall."""
_BISECT_TOL_MM = 1e-3
"""Bracket length (in depth) at which bisection stops."""
_NORMAL_PROBE_MM = 0.15
"""Half distance of the finite differences that give a wall's normal."""
_MAX_ROUNDS = 64
"""Coarse/fine hand-overs per ray before it is given up as a miss (never reached in practice)."""


@dataclass(frozen=True)
class RayCastSettings:
    """Accuracy and speed trade-offs of the ray caster.

    Attributes:
        coarse_step_mm: Largest horizontal step outside detail regions. Anything narrower
            than this must lie in a detail region or it may be stepped over.
        fine_step_px: Horizontal step inside detail regions in pixel footprints.
        grid_resolution_mm: Sampling of detail regions in the per-field cache.
        max_grid_samples: Cap on samples per detail region; larger regions get a coarser grid.
        max_range_mm: Rays give up beyond this depth.
    """

    coarse_step_mm: float = 10.0
    fine_step_px: float = 0.5
    grid_resolution_mm: float = 0.05
    max_grid_samples: int = 2_000_000
    max_range_mm: float = 10_000.0


@dataclass(frozen=True)
class Lighting:
    """A directional light plus ambient light.

    Attributes:
        direction: World direction towards the light (need not be normalised).
        ambient: Ambient share of the brightness.
        diffuse: Lambertian share of the brightness.
        tint: RGB multipliers of the light colour.
    """

    direction: tuple[float, float, float] = (0.3, -0.45, 1.0)
    ambient: float = 0.35
    diffuse: float = 0.65
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def unit_direction(self) -> FloatArray:
        """The direction towards the light, normalised."""
        d = np.asarray(self.direction, dtype=float)
        return d / np.linalg.norm(d)

    def jittered(self, rng: np.random.Generator, amount: float = 1.0) -> Lighting:
        """A random variation of this lighting: direction, brightness and colour tint.

        Args:
            rng: Random generator.
            amount: 0 (no change) to 1 (about 15 degrees, +-20 % brightness, +-6 % tint).

        Returns:
            The varied lighting.
        """
        d = self.unit_direction() + rng.normal(scale=0.25 * amount, size=3)
        d[2] = max(d[2], 0.2)
        brightness = 1.0 + amount * rng.uniform(-0.2, 0.2)
        tint = np.asarray(self.tint) * (1.0 + amount * rng.uniform(-0.06, 0.06, size=3))
        return Lighting(
            direction=(float(d[0]), float(d[1]), float(d[2])),
            ambient=self.ambient * brightness,
            diffuse=self.diffuse * brightness,
            tint=(float(tint[0]), float(tint[1]), float(tint[2])),
        )


RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Palette:
    """Albedo (RGB in 0-1) of every material, chosen by label.

    Attributes:
        table: Table top.
        plate: The plate the holes are cut into.
        clutter: Objects on the table.
        peg: The peg (metal shell of a plug).
        hole: Surfaces inside holes, before cavity darkening.
        nothing: Pixels whose ray hits nothing.
        cavity_depth_mm: Depth below a hole's rim at which cavity darkening is full.
        cavity_floor: Brightness factor at full cavity darkening.
    """

    table: RGB = (0.52, 0.48, 0.42)
    plate: RGB = (0.62, 0.64, 0.68)
    clutter: RGB = (0.30, 0.42, 0.62)
    peg: RGB = (0.80, 0.80, 0.82)
    hole: RGB = (0.42, 0.42, 0.45)
    nothing: RGB = (0.05, 0.05, 0.05)
    cavity_depth_mm: float = 6.0
    cavity_floor: float = 0.25

    def albedo(self, labels: NDArray[np.int32]) -> NDArray[np.float32]:
        """Albedo of each label.

        Args:
            labels: (N,) labels.

        Returns:
            (N, 3) float32 albedo.
        """
        out = np.empty((labels.size, 3), dtype=np.float32)
        out[:] = self.hole
        for label, colour in (
            (LABEL_NONE, self.nothing),
            (LABEL_TABLE, self.table),
            (LABEL_PLATE, self.plate),
            (LABEL_CLUTTER, self.clutter),
            (LABEL_PEG, self.peg),
        ):
            out[labels == label] = colour
        other = (labels >= 0) & (labels < LABEL_HOLE_BASE) & (labels > LABEL_PEG)
        out[other] = self.clutter
        return out


@dataclass(frozen=True)
class RenderResult:
    """One rendered RGB-D image with ground truth.

    Attributes:
        rgb: (H, W, 3) uint8 colour image.
        depth_mm: (H, W) uint16 depth along the optical axis in mm, 0 = missing.
        labels: (H, W) int32 label of the surface seen by each pixel, ``LABEL_NONE`` for
            none; unaffected by noise.
        normals: (H, W, 3) float32 world-frame unit normals of the seen surfaces (zero
            where nothing is hit); unaffected by noise.
    """

    rgb: NDArray[np.uint8]
    depth_mm: NDArray[np.uint16]
    labels: NDArray[np.int32]
    normals: NDArray[np.float32] | None = None


@dataclass(frozen=True)
class RayHits:
    """Where a bundle of rays meets the field.

    Attributes:
        t: (N,) ray parameter of the hit (depth for camera rays); NaN for a miss.
        labels: (N,) int32 labels, ``LABEL_NONE`` for a miss.
        normals: (N, 3) world unit normals, zero for a miss.
    """

    t: FloatArray
    labels: NDArray[np.int32]
    normals: FloatArray

    @property
    def hit(self) -> NDArray[np.bool_]:
        """True for rays that hit a surface."""
        return np.isfinite(self.t)


class DetailGrids:
    """Every detail region of a field sampled once on a fine grid, packed in flat arrays.

    Packing all regions into one flat array lets a batch of rays in different regions be
    looked up with a single gather.

    Args:
        field: The height field.
        settings: Grid resolution and size cap.
    """

    def __init__(self, field: HeightField, settings: RayCastSettings) -> None:
        self.regions: tuple[DetailRegion, ...] = tuple(field.detail_regions())
        boxes = np.array(
            [[r.xmin, r.ymin, r.xmax, r.ymax, r.zmin, r.zmax] for r in self.regions], dtype=float
        ).reshape(-1, 6)
        self.xmin, self.ymin, self.xmax, self.ymax, self.zmin, self.zmax = (
            boxes[:, i].copy() for i in range(6)
        )
        count = len(self.regions)
        self.res = np.empty(count)
        self.nx = np.empty(count, dtype=np.int64)
        self.ny = np.empty(count, dtype=np.int64)
        self.offset = np.zeros(count, dtype=np.int64)
        heights: list[FloatArray] = []
        labels: list[NDArray[np.int32]] = []
        total = 0
        for i, region in enumerate(self.regions):
            width, depth = region.xmax - region.xmin, region.ymax - region.ymin
            if not (width > 0 and depth > 0 and region.zmax >= region.zmin):
                raise InputError(f"detail region {i} is empty or inverted: {region}")
            res = max(settings.grid_resolution_mm, math.sqrt(width * depth / settings.max_grid_samples))
            nx, ny = max(1, math.ceil(width / res)), max(1, math.ceil(depth / res))
            xs = region.xmin + (np.arange(nx) + 0.5) * res
            ys = region.ymin + (np.arange(ny) + 0.5) * res
            gx, gy = np.meshgrid(xs, ys)
            points = np.column_stack([gx.ravel(), gy.ravel()])
            # Clamping to the declared z range keeps the coarse "solid block" view of the
            # region conservative and guarantees a hit on reaching the region's bottom.
            heights.append(np.clip(np.asarray(field.height(points), dtype=float), region.zmin, region.zmax))
            labels.append(np.asarray(field.label(points), dtype=np.int32))
            self.res[i], self.nx[i], self.ny[i], self.offset[i] = res, nx, ny, total
            total += nx * ny
        self.height = np.concatenate(heights) if heights else np.zeros(0)
        self.label = np.concatenate(labels) if labels else np.zeros(0, dtype=np.int32)
        if count:
            self.union = (self.xmin.min(), self.ymin.min(), self.xmax.max(), self.ymax.max())
        else:
            self.union = (math.inf, math.inf, -math.inf, -math.inf)
        self._rim_by_label = {r.label: r.zmax for r in self.regions}

    def region_at(self, x: FloatArray, y: FloatArray) -> IntArray:
        """Index of the detail region containing each point, -1 for none.

        Where regions overlap, the one reaching highest wins, so the coarse field stays an
        upper bound of the true one.

        Args:
            x: (N,) world x.
            y: (N,) world y.

        Returns:
            (N,) region indices.
        """
        out = np.full(x.shape, -1, dtype=np.int64)
        ux0, uy0, ux1, uy1 = self.union
        candidates = np.flatnonzero((x >= ux0) & (x <= ux1) & (y >= uy0) & (y <= uy1))
        if candidates.size == 0:
            return out
        cx, cy = x[candidates], y[candidates]
        best = np.full(candidates.shape, -math.inf)
        found = np.full(candidates.shape, -1, dtype=np.int64)
        for i in range(len(self.regions)):
            inside = (
                (cx >= self.xmin[i])
                & (cx <= self.xmax[i])
                & (cy >= self.ymin[i])
                & (cy <= self.ymax[i])
                & (self.zmax[i] > best)
            )
            found[inside] = i
            best[inside] = self.zmax[i]
        out[candidates] = found
        return out

    def cell_index(self, region: IntArray, x: FloatArray, y: FloatArray) -> IntArray:
        """Flat index of the grid cell under each point, clamped into its region.

        Args:
            region: (N,) region index per point (all >= 0).
            x: (N,) world x.
            y: (N,) world y.

        Returns:
            (N,) indices into :attr:`height` and :attr:`label`.
        """
        res = self.res[region]
        nx = self.nx[region]
        ix = np.clip(np.floor((x - self.xmin[region]) / res).astype(np.int64), 0, nx - 1)
        iy = np.clip(np.floor((y - self.ymin[region]) / res).astype(np.int64), 0, self.ny[region] - 1)
        return self.offset[region] + iy * nx + ix

    def rim_height(self, label: int) -> float | None:
        """Top of the detail region of a label (a hole's rim), or None."""
        return self._rim_by_label.get(label)


class _FieldCache:
    """Per-field data kept between renderings: the detail grids."""

    def __init__(self, field: HeightField, settings: RayCastSettings) -> None:
        self.field = field
        self.settings = settings
        self.grids = DetailGrids(field, settings)

    def matches(self, field: HeightField, settings: RayCastSettings) -> bool:
        return (
            self.field is field
            and self.settings == settings
            and tuple(field.detail_regions()) == self.grids.regions
        )


_CACHE: OrderedDict[int, _FieldCache] = OrderedDict()
_CACHE_SIZE = 8


def field_cache(field: HeightField, settings: RayCastSettings) -> DetailGrids:
    """The cached detail grids of a field, built on first use.

    The cache assumes a field does not change while its detail regions stay the same;
    a field that changes its surface must be a new object or call :func:`clear_cache`.

    Args:
        field: The height field.
        settings: Ray-casting settings the grids depend on.

    Returns:
        The field's detail grids.
    """
    key = id(field)
    entry = _CACHE.get(key)
    if entry is None or not entry.matches(field, settings):
        entry = _FieldCache(field, settings)
        _CACHE[key] = entry
    _CACHE.move_to_end(key)
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return entry.grids


def clear_cache() -> None:
    """Forgets every cached field."""
    _CACHE.clear()


class _RayCaster:
    """Casts one bundle of rays from a common origin into one field."""

    def __init__(
        self,
        field: HeightField,
        grids: DetailGrids,
        origin: FloatArray,
        directions: FloatArray,
        settings: RayCastSettings,
        rad_per_px: float,
    ) -> None:
        self.field = field
        self.grids = grids
        self.o = origin
        self.d = directions
        self.settings = settings
        self.rad_per_px = rad_per_px
        n = len(directions)
        self.dxy = np.maximum(np.hypot(directions[:, 0], directions[:, 1]), 1e-12)
        self.t_hit = np.full(n, np.nan)
        self.labels = np.full(n, LABEL_NONE, dtype=np.int32)
        self.normals = np.zeros((n, 3))

    # --- height and label queries -------------------------------------------------------

    def _points(self, ids: IntArray, t: FloatArray) -> FloatArray:
        return self.o + t[:, None] * self.d[ids]

    def _field_height(self, x: FloatArray, y: FloatArray) -> FloatArray:
        if x.size == 0:
            return np.zeros(0)
        return np.asarray(self.field.height(np.column_stack([x, y])), dtype=float)

    def _coarse_height(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, IntArray]:
        """Field height with every detail region raised to a solid block at its zmax."""
        region = self.grids.region_at(x, y)
        h = np.empty(x.shape)
        inside = region >= 0
        h[inside] = self.grids.zmax[region[inside]]
        h[~inside] = self._field_height(x[~inside], y[~inside])
        return h, region

    def _true_height(self, x: FloatArray, y: FloatArray) -> FloatArray:
        region = self.grids.region_at(x, y)
        h = np.empty(x.shape)
        inside = region >= 0
        h[inside] = self.grids.height[self.grids.cell_index(region[inside], x[inside], y[inside])]
        h[~inside] = self._field_height(x[~inside], y[~inside])
        return h

    def _true_label(self, x: FloatArray, y: FloatArray) -> NDArray[np.int32]:
        region = self.grids.region_at(x, y)
        out = np.empty(x.shape, dtype=np.int32)
        inside = region >= 0
        out[inside] = self.grids.label[self.grids.cell_index(region[inside], x[inside], y[inside])]
        if (~inside).any():
            out[~inside] = np.asarray(
                self.field.label(np.column_stack([x[~inside], y[~inside]])), dtype=np.int32
            )
        return out

    # --- the cast --------------------------------------------------------------------------

    def run(self) -> RayHits:
        zmin, zmax = (float(v) for v in self.field.z_range)
        dz = self.d[:, 2]
        oz = self.o[2]
        max_range = self.settings.max_range_mm
        with np.errstate(divide="ignore", invalid="ignore"):
            t_top = (zmax - oz) / dz
            t_bottom = (zmin - oz) / dz
        down = dz < 0
        up = dz > 0
        t_lo = np.zeros(len(dz))
        t_hi = np.full(len(dz), max_range)
        t_lo[down] = np.maximum(t_top[down], 0.0)
        t_hi[down] = np.minimum(t_bottom[down], max_range)
        t_lo[up] = np.maximum(t_bottom[up], 0.0)
        t_hi[up] = np.minimum(t_top[up], max_range)
        flat = ~down & ~up
        if not zmin <= oz <= zmax:
            t_hi[flat] = -1.0
        self.t_hi = t_hi
        ids = np.flatnonzero(t_lo <= t_hi)
        t = t_lo[ids]
        prev_t = np.full(ids.shape, np.nan)
        prev_h = np.full(ids.shape, np.nan)
        for _ in range(_MAX_ROUNDS):
            if ids.size == 0:
                break
            ids, t, prev_t, prev_h = self._coarse_march(ids, t, prev_t, prev_h)
        return RayHits(t=self.t_hit, labels=self.labels, normals=self.normals)

    def _coarse_march(
        self, ids: IntArray, t: FloatArray, prev_t: FloatArray, prev_h: FloatArray
    ) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
        """Marches rays on the coarse field until each hits, misses or enters a region.

        Returns:
            The rays that left a detail region without a hit, with their state, to march on.
        """
        step_t = self.settings.coarse_step_mm / self.dxy
        found: list[tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray]] = []
        while ids.size:
            p = self._points(ids, t)
            h, _ = self._coarse_height(p[:, 0], p[:, 1])
            below = p[:, 2] <= h + _ON_SURFACE_MM
            if below.any():
                first = np.isnan(prev_t[below])
                ta = np.where(first, t[below], prev_t[below])
                ha = np.where(first, h[below], prev_h[below])
                found.append((ids[below], ta, t[below], ha, h[below]))
            above = ~below
            ids, t, h = ids[above], t[above], h[above]
            exhausted = t >= self.t_hi[ids]
            ids, t, h = ids[~exhausted], t[~exhausted], h[~exhausted]
            dz = self.d[ids, 2]
            t_next = t + step_t[ids]
            with np.errstate(divide="ignore", invalid="ignore"):
                t_plane = np.where(dz < 0, (h - self.o[2]) / dz, np.inf)
            t_next = np.minimum(np.minimum(t_next, t_plane), self.t_hi[ids])
            prev_t, prev_h, t = t, h, np.maximum(t_next, t)
        if not found:
            return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros(0)
        ids, ta, tb, ha, hb = (np.concatenate(parts) for parts in zip(*found, strict=True))

        def coarse(sel: IntArray, x: FloatArray, y: FloatArray) -> FloatArray:
            return self._coarse_height(x, y)[0]

        ta, tb, ha, hb, wall = self._refine(ids, ta, tb, ha, hb, coarse)
        p = self._points(ids, tb)
        region = self.grids.region_at(p[:, 0], p[:, 1])
        into_region = region >= 0
        done = ~into_region
        self._record(ids[done], ta[done], tb[done], wall[done])
        return self._fine_march(ids[into_region], region[into_region], ta[into_region])

    def _fine_march(
        self, ids: IntArray, region: IntArray, t_start: FloatArray
    ) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
        """Marches rays inside one detail region each, on its cached grid.

        Returns:
            Rays that left their region without a hit, with the state to resume coarsely.
        """
        g = self.grids
        o, d = self.o, self.d[ids]
        with np.errstate(divide="ignore", invalid="ignore"):
            bounds = [
                ((g.xmin[region] - o[0]) / d[:, 0], (g.xmax[region] - o[0]) / d[:, 0]),
                ((g.ymin[region] - o[1]) / d[:, 1], (g.ymax[region] - o[1]) / d[:, 1]),
                ((g.zmin[region] - o[2]) / d[:, 2], (g.zmax[region] - o[2]) / d[:, 2]),
            ]
        t_in = t_start.copy()
        t_out = np.full(ids.shape, np.inf)
        for axis, (a, b) in enumerate(bounds):
            parallel = d[:, axis] == 0
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            t_in = np.where(parallel, t_in, np.maximum(t_in, lo))
            t_out = np.where(parallel, t_out, np.minimum(t_out, hi))
        t_out = np.minimum(t_out, self.t_hi[ids])
        t_in = np.minimum(t_in, t_out)
        footprint = self.settings.fine_step_px * self.rad_per_px * np.maximum(t_in, 1.0)
        step_t = np.maximum(g.res[region], footprint * np.linalg.norm(d, axis=1)) / self.dxy[ids]

        region_of = np.full(len(self.d), -1, dtype=np.int64)
        region_of[ids] = region

        def fine_height(sel: IntArray, x: FloatArray, y: FloatArray) -> FloatArray:
            return g.height[g.cell_index(region_of[sel], x, y)]

        t, t_end, step = t_in, t_out, step_t
        prev_t = np.full(ids.shape, np.nan)
        prev_h = np.full(ids.shape, np.nan)
        found: list[tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray]] = []
        leaving: list[tuple[IntArray, FloatArray, FloatArray]] = []
        while ids.size:
            p = self._points(ids, t)
            h = fine_height(ids, p[:, 0], p[:, 1])
            below = p[:, 2] <= h + _ON_SURFACE_MM
            if below.any():
                first = np.isnan(prev_t[below])
                found.append(
                    (
                        ids[below],
                        np.where(first, t[below], prev_t[below]),
                        t[below],
                        np.where(first, h[below], prev_h[below]),
                        h[below],
                    )
                )
            above = ~below
            ids, t, h, t_end, step = ids[above], t[above], h[above], t_end[above], step[above]
            out = t >= t_end
            if out.any():
                leaving.append((ids[out], t[out], h[out]))
            keep = ~out
            ids, t, h, t_end, step = ids[keep], t[keep], h[keep], t_end[keep], step[keep]
            dz = self.d[ids, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                t_plane = np.where(dz < 0, (h - self.o[2]) / dz, np.inf)
            t_next = np.minimum(np.minimum(t + step, t_plane), t_end)
            prev_t, prev_h, t = t, h, np.maximum(t_next, t)
        if found:
            f_ids, ta, tb, ha, hb = (np.concatenate(parts) for parts in zip(*found, strict=True))
            ta, tb, ha, hb, wall = self._refine(f_ids, ta, tb, ha, hb, fine_height)
            self._record(f_ids, ta, tb, wall)
        if not leaving:
            return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros(0)
        l_ids, l_t, l_h = (np.concatenate(parts) for parts in zip(*leaving, strict=True))
        # Resume just past the region's boundary so the coarse march does not re-enter it.
        nudge = 1e-6 * np.maximum(l_t, 1.0) + 1e-4 / self.dxy[l_ids]
        return l_ids, l_t + nudge, l_t, l_h

    def _refine(
        self,
        ids: IntArray,
        ta: FloatArray,
        tb: FloatArray,
        ha: FloatArray,
        hb: FloatArray,
        height: Callable[[IntArray, FloatArray, FloatArray], FloatArray],
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
        """Narrows brackets (above at ``ta``, below at ``tb``) to the surface crossing.

        A crossing of a flat face is found exactly from the plane of ``hb``; others are
        bisected.

        Returns:
            ``ta, tb, ha, hb`` of the converged brackets and whether each is a wall.
        """
        dz = self.d[ids, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t_plane = np.where(dz != 0, (hb - self.o[2]) / dz, tb)
        flat = (t_plane >= ta - 1e-9) & (t_plane <= tb + 1e-9) & (np.abs(hb - ha) <= _WALL_STEP_MM)
        check = np.flatnonzero(flat & (np.abs(t_plane - tb) > _BISECT_TOL_MM))
        if check.size:
            p = self._points(ids[check], t_plane[check])
            h_plane = height(ids[check], p[:, 0], p[:, 1])
            flat[check] = np.abs(h_plane - hb[check]) <= _WALL_STEP_MM
        ta, tb = ta.copy(), tb.copy()
        tb[flat] = np.clip(t_plane[flat], ta[flat], tb[flat])
        ta[flat] = tb[flat]
        open_ = np.flatnonzero(~flat & (tb - ta > _BISECT_TOL_MM))
        if open_.size:
            longest = float((tb[open_] - ta[open_]).max())
            for _ in range(max(1, math.ceil(math.log2(longest / _BISECT_TOL_MM)))):
                tm = 0.5 * (ta[open_] + tb[open_])
                p = self._points(ids[open_], tm)
                hm = height(ids[open_], p[:, 0], p[:, 1])
                below = p[:, 2] <= hm + _ON_SURFACE_MM
                tb[open_] = np.where(below, tm, tb[open_])
                hb[open_] = np.where(below, hm, hb[open_])
                ta[open_] = np.where(below, ta[open_], tm)
                ha[open_] = np.where(below, ha[open_], hm)
        wall = ~flat & (hb - ha > _WALL_STEP_MM)
        return ta, tb, ha, hb, wall

    def _record(self, ids: IntArray, ta: FloatArray, tb: FloatArray, wall: NDArray[np.bool_]) -> None:
        """Stores depth, label and normal of converged hits."""
        if ids.size == 0:
            return
        pb = self._points(ids, tb)
        labels = self._true_label(pb[:, 0], pb[:, 1])
        normals = np.zeros((ids.size, 3))
        normals[:, 2] = 1.0
        w = np.flatnonzero(wall)
        if w.size:
            pa = self._points(ids[w], ta[w])
            lower = self._true_label(pa[:, 0], pa[:, 1])
            labels[w] = np.where(lower >= LABEL_HOLE_BASE, lower, labels[w])
            normals[w] = self._wall_normals(pb[w], self.d[ids[w]])
        self.t_hit[ids] = tb
        self.labels[ids] = labels
        self.normals[ids] = normals

    def _wall_normals(self, points: FloatArray, directions: FloatArray) -> FloatArray:
        """Horizontal normals of walls from the field's height gradient, facing the ray."""
        e = _NORMAL_PROBE_MM
        x, y = points[:, 0], points[:, 1]
        stacked_x = np.concatenate([x + e, x - e, x, x])
        stacked_y = np.concatenate([y, y, y + e, y - e])
        h = self._true_height(stacked_x, stacked_y).reshape(4, -1)
        n = np.zeros_like(points)
        n[:, 0] = h[1] - h[0]
        n[:, 1] = h[3] - h[2]
        length = np.hypot(n[:, 0], n[:, 1])
        degenerate = length < 1e-9
        n[degenerate, :2] = -directions[degenerate, :2]
        length = np.hypot(n[:, 0], n[:, 1])
        n[:, :2] /= np.maximum(length, 1e-12)[:, None]
        facing_away = np.einsum("ij,ij->i", n, directions) > 0
        n[facing_away] *= -1.0
        return n


def camera_rays(intrinsics: CameraIntrinsics, T_world_camera: FloatArray) -> tuple[FloatArray, FloatArray]:
    """World origin and directions of every pixel's ray, row-major.

    Directions have a camera-frame z of 1, so a ray parameter equals depth.

    Args:
        intrinsics: Pinhole intrinsics.
        T_world_camera: Camera optical frame in the world.

    Returns:
        Origin (3,) and directions (H*W, 3).
    """
    u = (np.arange(intrinsics.width) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(intrinsics.height) - intrinsics.cy) / intrinsics.fy
    R = T_world_camera[:3, :3]
    # d = R @ [u, v, 1] for every pixel, as an outer sum rather than a (N, 3) matmul.
    d = (
        R[:, 2][None, None, :]
        + v[:, None, None] * R[:, 1][None, None, :]
        + u[None, :, None] * R[:, 0][None, None, :]
    )
    return T_world_camera[:3, 3].copy(), d.reshape(-1, 3)


def cast_rays(
    field: HeightField,
    origin: FloatArray,
    directions: FloatArray,
    *,
    rad_per_px: float = 1.0 / 920.0,
    settings: RayCastSettings | None = None,
) -> RayHits:
    """Casts rays from one origin into a height field.

    Args:
        field: The world.
        origin: (3,) world origin of every ray.
        directions: (N, 3) world directions; the hit parameter ``t`` is in their units.
        rad_per_px: Angular size of a pixel, which sets the fine step.
        settings: Ray-casting settings; defaults when None.

    Returns:
        The hits.
    """
    settings = settings or RayCastSettings()
    grids = field_cache(field, settings)
    return _RayCaster(field, grids, np.asarray(origin, float), np.asarray(directions, float), settings, rad_per_px).run()


def shade(
    hits: RayHits,
    directions: FloatArray,
    grids: DetailGrids,
    origin: FloatArray,
    lighting: Lighting,
    palette: Palette,
) -> NDArray[np.uint8]:
    """Lambertian colour of each hit, with cavity darkening inside holes.

    Args:
        hits: Ray hits.
        directions: (N, 3) ray directions used for the hits.
        grids: Detail grids of the field (hole rims).
        origin: Ray origin.
        lighting: Light.
        palette: Materials.

    Returns:
        (N, 3) uint8 colours.
    """
    albedo = palette.albedo(hits.labels)
    brightness = np.full(hits.t.shape, 1.0, dtype=np.float32)
    hit = hits.hit
    lambert = np.clip(hits.normals @ lighting.unit_direction(), 0.0, None).astype(np.float32)
    brightness[hit] = lighting.ambient + lighting.diffuse * lambert[hit]
    z = origin[2] + hits.t * directions[:, 2]
    for label in np.unique(hits.labels[hits.labels >= LABEL_HOLE_BASE]):
        rim = grids.rim_height(int(label))
        if rim is None:
            continue
        sel = hits.labels == label
        below_rim = np.clip((rim - z[sel]) / palette.cavity_depth_mm, 0.0, 1.0)
        brightness[sel] *= (1.0 - (1.0 - palette.cavity_floor) * below_rim).astype(np.float32)
    colour = albedo * brightness[:, None] * np.asarray(lighting.tint, dtype=np.float32)
    return np.clip(np.rint(colour * 255.0), 0, 255).astype(np.uint8)


def render(
    field: HeightField,
    intrinsics: CameraIntrinsics,
    T_world_camera: NDArray[np.float64],
    *,
    noise: NoiseProfile | None = None,
    rng: np.random.Generator | None = None,
    lighting: Lighting | None = None,
    palette: Palette | None = None,
    settings: RayCastSettings | None = None,
) -> RenderResult:
    """Renders an RGB-D image of a height field.

    Args:
        field: The world.
        intrinsics: Pinhole intrinsics of the camera.
        T_world_camera: Optical frame (x right, y down, z forward) in the world.
        noise: Sensor imperfections; None (or a clean profile) renders a perfect image.
        rng: Random generator for noise and lighting jitter; a fixed seed when None.
        lighting: Light; the default light when None. Jittered when the noise profile asks.
        palette: Materials; the default palette when None.
        settings: Ray-casting settings; defaults when None.

    Returns:
        Colour, depth, labels and normals.

    Raises:
        InputError: If the pose is not a rigid transform or the intrinsics are not
            :class:`~bt_insert.cell.CameraIntrinsics`.
    """
    if not isinstance(intrinsics, CameraIntrinsics):
        raise InputError(f"render: intrinsics must be CameraIntrinsics, got {type(intrinsics).__name__}")
    try:
        T = check_transform(T_world_camera, "render: T_world_camera")
    except ValueError as error:
        raise InputError(str(error)) from None
    settings = settings or RayCastSettings()
    rng = rng if rng is not None else np.random.default_rng(0)
    lighting = lighting or Lighting()
    if noise is not None and noise.lighting_jitter > 0:
        lighting = lighting.jittered(rng, noise.lighting_jitter)
    origin, directions = camera_rays(intrinsics, T)
    grids = field_cache(field, settings)
    rad_per_px = 1.0 / math.sqrt(intrinsics.fx * intrinsics.fy)
    hits = _RayCaster(field, grids, origin, directions, settings, rad_per_px).run()
    h, w = intrinsics.height, intrinsics.width
    rgb = shade(hits, directions, grids, origin, lighting, palette or Palette()).reshape(h, w, 3)
    depth = np.where(hits.hit, hits.t, 0.0).reshape(h, w)
    if noise is not None and not noise.is_clean:
        depth = noise.corrupt_depth(depth, rng)
        rgb = noise.corrupt_rgb(rgb, rng)
    depth = np.rint(depth)
    depth[(depth > np.iinfo(np.uint16).max) | (depth < 0)] = 0
    return RenderResult(
        rgb=rgb,
        depth_mm=depth.astype(np.uint16),
        labels=hits.labels.reshape(h, w),
        normals=hits.normals.astype(np.float32).reshape(h, w, 3),
    )

