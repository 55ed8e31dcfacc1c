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
   skipped. A flat surface is found exactly in two samples. Where the ray is above
   everything within two tiles around (:class:`CoarseTiles`), it drops to that height in
   one step without asking the field: most of an overview is open table.
3. When a step ends below the surface, bisection between the last two samples finds the
   crossing; equal heights on both sides mean a top face, a step up means a wall.
4. If the crossing is a detail block, a *fine march* continues inside that region on a
   cached grid sampling of the field (``grid_resolution_mm``), with horizontal steps of
   about half a pixel footprint, until it hits or leaves the region.

Everything learnt about a field (detail grids, coarse tiles) is cached per field object
(:func:`field_cache`), so only the first rendering of a scene pays for sampling it.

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
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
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
_PREBUILD_TILES = 4096
"""Largest number of coarse tiles built ahead of a rendering (about 4 m^2 of table)."""


@dataclass(frozen=True)
class RayCastSettings:
    """Accuracy and speed trade-offs of the ray caster.

    Attributes:
        coarse_step_mm: Largest horizontal step outside detail regions. Anything narrower
            than this must lie in a detail region or it may be stepped over. Detail
            regions that stand above their surroundings shorten it to their own size.
        fine_step_px: Horizontal step inside detail regions in pixel footprints.
        grid_resolution_mm: Sampling of detail regions in the per-field cache.
        max_grid_samples: Cap on samples per detail region; larger regions get a coarser grid.
        max_range_mm: Rays give up beyond this depth.
    """

    coarse_step_mm: float = 20.0
    fine_step_px: float = 0.5
    grid_resolution_mm: float = 0.05
    max_grid_samples: int = 120_000
    max_range_mm: float = 10_000.0

    def __post_init__(self) -> None:
        for name in ("coarse_step_mm", "fine_step_px", "grid_resolution_mm", "max_range_mm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"RayCastSettings.{name} must be positive, got {value}")
        if self.max_grid_samples < 1:
            raise InputError(
                f"RayCastSettings.max_grid_samples must be >= 1, got {self.max_grid_samples}"
            )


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
        # One row per label from LABEL_NONE up to the first hole label; every hole shares
        # the last row, and unnamed labels below the holes look like clutter.
        table = np.empty((LABEL_HOLE_BASE + 2, 3), dtype=np.float32)
        table[:] = self.clutter
        for label, colour in (
            (LABEL_NONE, self.nothing),
            (LABEL_TABLE, self.table),
            (LABEL_PLATE, self.plate),
            (LABEL_CLUTTER, self.clutter),
            (LABEL_PEG, self.peg),
        ):
            table[label - LABEL_NONE] = colour
        table[-1] = self.hole
        rows = np.clip(labels - LABEL_NONE, 0, len(table) - 1)
        return table[rows]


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
    normals: NDArray[np.float32]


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


def height_and_label(
    field: HeightField, points: FloatArray
) -> tuple[FloatArray, NDArray[np.int32]]:
    """Height and label at the same points, in one pass when the field offers one.

    Scenes compute both together (``height_and_label``); the protocol only promises the
    two separate queries.

    Args:
        field: The height field.
        points: (N, 2) world points.

    Returns:
        (N,) heights and (N,) labels.
    """
    both = getattr(field, "height_and_label", None)
    if callable(both):
        h, label = both(points)
    else:
        h, label = field.height(points), field.label(points)
    return np.asarray(h, dtype=float), np.asarray(label, dtype=np.int32)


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
            res = max(
                settings.grid_resolution_mm, math.sqrt(width * depth / settings.max_grid_samples)
            )
            nx, ny = max(1, math.ceil(width / res)), max(1, math.ceil(depth / res))
            xs = region.xmin + (np.arange(nx) + 0.5) * res
            ys = region.ymin + (np.arange(ny) + 0.5) * res
            gx, gy = np.meshgrid(xs, ys)
            points = np.column_stack([gx.ravel(), gy.ravel()])
            sampled, sampled_labels = height_and_label(field, points)
            # The box's z range must bound every sample: the coarse march treats the box as
            # a solid block up to zmax, and a ray reaching zmin must have hit. Widening a
            # declared range that is too tight keeps both true.
            self.zmin[i] = min(region.zmin, float(sampled.min()))
            self.zmax[i] = max(region.zmax, float(sampled.max()))
            heights.append(sampled)
            labels.append(sampled_labels)
            self.res[i], self.nx[i], self.ny[i], self.offset[i] = res, nx, ny, total
            total += nx * ny
        self.height = np.concatenate(heights) if heights else np.zeros(0)
        self.label = np.concatenate(labels) if labels else np.zeros(0, dtype=np.int32)
        if count:
            self.union = (self.xmin.min(), self.ymin.min(), self.xmax.max(), self.ymax.max())
        else:
            self.union = (math.inf, math.inf, -math.inf, -math.inf)
        self._rim_by_label = {
            r.label: float(z) for r, z in zip(self.regions, self.zmax, strict=True)
        }
        self.coarse_step_mm = min([settings.coarse_step_mm, *self._standing_sizes(field)])

    def _standing_sizes(self, field: HeightField) -> list[float]:
        """Smallest side of every region that rises above the surface just around it.

        Such a region is a solid block to the coarse march, which must not step over it.
        A region flush with its surroundings (a hole in the plate) cannot be stepped over.
        """
        sizes = []
        ring = np.linspace(0.0, 1.0, 9)
        for i in range(len(self.regions)):
            x0, y0, x1, y1 = (
                self.xmin[i] - 0.5,
                self.ymin[i] - 0.5,
                self.xmax[i] + 0.5,
                self.ymax[i] + 0.5,
            )
            xs, ys = x0 + ring * (x1 - x0), y0 + ring * (y1 - y0)
            points = np.vstack(
                [
                    np.column_stack([xs, np.full_like(xs, y0)]),
                    np.column_stack([xs, np.full_like(xs, y1)]),
                    np.column_stack([np.full_like(ys, x0), ys]),
                    np.column_stack([np.full_like(ys, x1), ys]),
                ]
            )
            if self.zmax[i] > float(np.max(field.height(points))) + _ON_SURFACE_MM:
                sizes.append(float(min(self.xmax[i] - self.xmin[i], self.ymax[i] - self.ymin[i])))
        return sizes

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
        iy = np.clip(
            np.floor((y - self.ymin[region]) / res).astype(np.int64), 0, self.ny[region] - 1
        )
        return self.offset[region] + iy * nx + ix

    def rim_height(self, label: int) -> float | None:
        """Top of the detail region of a label (a hole's rim), or None."""
        return self._rim_by_label.get(label)


class CoarseTiles:
    """A lazily grown cache of the field outside detail regions, in square tiles.

    Outside detail regions the field is made of large flat pieces, so most tiles (the open
    table, the plate's interior) hold a single height and label. Such a *uniform* tile
    answers queries from the cache; a *mixed* tile (it contains a wall, such as the plate
    edge) sends its queries to the field itself, so walls stay exact. Uniformity is judged
    on a sample lattice finer than ``RayCastSettings.coarse_step_mm``, the size below which
    coarse objects are not guaranteed to be seen anyway.

    Every tile also knows the highest surface around it (:attr:`SKIP_RADIUS` tiles each
    way, detail blocks included), which lets a ray skip empty space in one step.

    Args:
        field: The height field.
        grids: Its detail regions; samples inside them do not count.
        tile_mm: Side of a tile.
        lattice: Samples per tile side.
        max_tiles: Cap on the cached tile grid; queries beyond it go to the field.
    """

    SKIP_RADIUS = 2
    _UNKNOWN, _UNIFORM, _MIXED = 0, 1, 2

    def __init__(
        self,
        field: HeightField,
        grids: DetailGrids,
        tile_mm: float = 32.0,
        lattice: int = 17,
        max_tiles: int = 1_000_000,
    ) -> None:
        self.field = field
        self.grids = grids
        self.tile = tile_mm
        self.lattice = lattice
        self.max_tiles = max_tiles
        self.ix0 = self.iy0 = 0
        self.state = np.zeros((0, 0), dtype=np.int8)
        self.height = np.zeros((0, 0))
        self.label = np.zeros((0, 0), dtype=np.int32)
        self.top = np.zeros((0, 0))
        self._around: FloatArray | None = None

    @property
    def skip_mm(self) -> float:
        """Horizontal distance a ray may travel while :meth:`highest_around` holds."""
        return self.SKIP_RADIUS * self.tile

    def locate(self, x: FloatArray, y: FloatArray) -> tuple[IntArray, NDArray[np.bool_]]:
        """Flat index of the cached tile under each point, and whether it is cached.

        Args:
            x: (N,) world x.
            y: (N,) world y.

        Returns:
            (N,) flat indices (only valid where cached) and (N,) cached flags.
        """
        ny, nx = self.state.shape
        jx = np.floor(x / self.tile).astype(np.int64) - self.ix0
        jy = np.floor(y / self.tile).astype(np.int64) - self.iy0
        ok = (jx >= 0) & (jx < nx) & (jy >= 0) & (jy < ny)
        return jy * nx + jx, ok

    def cover_box(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """Builds every tile overlapping a world box (within ``max_tiles``).

        Args:
            x0: Lower x.
            y0: Lower y.
            x1: Upper x.
            y1: Upper y.
        """
        ix = np.arange(math.floor(x0 / self.tile), math.floor(x1 / self.tile) + 1)
        iy = np.arange(math.floor(y0 / self.tile), math.floor(y1 / self.tile) + 1)
        if ix.size * iy.size > self.max_tiles:
            return
        gx, gy = (g.ravel() for g in np.meshgrid(ix, iy))
        self._cover(gx, gy)
        jx, jy = gx - self.ix0, gy - self.iy0
        ny, nx = self.state.shape
        ok = (jx >= 0) & (jx < nx) & (jy >= 0) & (jy < ny)
        if ok.any():
            self._build(jx[ok], jy[ok])

    def highest_around(self, index: IntArray, cached: NDArray[np.bool_]) -> FloatArray:
        """Highest surface within :attr:`skip_mm` of located points (inf where unknown).

        Args:
            index: Flat tile indices from :meth:`locate`.
            cached: Cached flags from :meth:`locate`.

        Returns:
            (N,) upper bounds of the field near the points.
        """
        if self._around is None:
            size = 2 * self.SKIP_RADIUS + 1
            kernel = np.ones((size, size), np.uint8)
            padded = np.pad(self.top, self.SKIP_RADIUS, constant_values=np.inf)
            dilated = cv2.dilate(padded.astype(np.float32), kernel, borderValue=np.inf)
            r = self.SKIP_RADIUS
            around = dilated[r : r + self.top.shape[0], r : r + self.top.shape[1]]
            self._around = around.astype(float).ravel()
        if cached.all():
            return self._around[index]
        out = np.full(index.shape, np.inf)
        out[cached] = self._around[index[cached]]
        return out

    def query(
        self,
        x: FloatArray,
        y: FloatArray,
        want_label: bool,
        located: tuple[IntArray, NDArray[np.bool_]] | None = None,
    ) -> tuple[FloatArray, NDArray[np.int32] | None]:
        """Height (and label) of the field at points outside every detail region.

        Args:
            x: (N,) world x.
            y: (N,) world y.
            want_label: Also return labels.
            located: The points' :meth:`locate` result, when already known.

        Returns:
            (N,) heights and (N,) labels (None unless asked for).
        """
        index, cached = located if located is not None else self.locate(x, y)
        if not cached.all():
            self._cover(
                np.floor(x / self.tile).astype(np.int64), np.floor(y / self.tile).astype(np.int64)
            )
            index, cached = self.locate(x, y)
        state = np.full(x.shape, self._MIXED, dtype=np.int8)
        state[cached] = self.state.ravel()[index[cached]]
        unknown = state == self._UNKNOWN
        if unknown.any():
            nx = self.state.shape[1]
            self._build(index[unknown] % nx, index[unknown] // nx)
            state[cached] = self.state.ravel()[index[cached]]
        uniform = state == self._UNIFORM
        h = np.empty(x.shape)
        h[uniform] = self.height.ravel()[index[uniform]]
        exact = ~uniform
        points = np.column_stack([x[exact], y[exact]]) if exact.any() else None
        if not want_label:
            if points is not None:
                h[exact] = np.asarray(self.field.height(points), dtype=float)
            return h, None
        labels = np.empty(x.shape, dtype=np.int32)
        labels[uniform] = self.label.ravel()[index[uniform]]
        if points is not None:
            h[exact], labels[exact] = height_and_label(self.field, points)
        return h, labels

    def _cover(self, ix: IntArray, iy: IntArray) -> None:
        """Grows the tile arrays to cover the given tiles, within ``max_tiles``."""
        if ix.size == 0:
            return
        ny, nx = self.state.shape
        lo_x, hi_x, lo_y, hi_y = int(ix.min()), int(ix.max()), int(iy.min()), int(iy.max())
        if nx and ny:
            lo_x, hi_x = min(lo_x, self.ix0), max(hi_x, self.ix0 + nx - 1)
            lo_y, hi_y = min(lo_y, self.iy0), max(hi_y, self.iy0 + ny - 1)
            if (lo_x, lo_y, hi_x, hi_y) == (
                self.ix0,
                self.iy0,
                self.ix0 + nx - 1,
                self.iy0 + ny - 1,
            ):
                return
        new_nx, new_ny = hi_x - lo_x + 1, hi_y - lo_y + 1
        if new_nx * new_ny > self.max_tiles:
            return
        ox, oy = self.ix0 - lo_x, self.iy0 - lo_y

        def grown(old: NDArray[Any], fill: float) -> NDArray[Any]:
            new = np.full((new_ny, new_nx), fill, dtype=old.dtype)
            new[oy : oy + ny, ox : ox + nx] = old
            return new

        self.state = grown(self.state, self._UNKNOWN)
        self.height = grown(self.height, 0.0)
        self.label = grown(self.label, 0)
        self.top = grown(self.top, np.inf)
        self.ix0, self.iy0 = lo_x, lo_y
        self._around = None

    def _build(self, jx: IntArray, jy: IntArray) -> None:
        """Samples the unknown tiles among the given ones and classifies them."""
        ny, nx = self.state.shape
        needed = np.zeros((ny, nx), dtype=bool)
        needed[jy, jx] = True
        ty, tx = np.nonzero(needed & (self.state == self._UNKNOWN))
        if ty.size == 0:
            return
        k = np.linspace(0.0, 1.0, self.lattice) * self.tile
        gx = ((tx + self.ix0) * self.tile)[:, None, None] + k[None, None, :]
        gy = ((ty + self.iy0) * self.tile)[:, None, None] + k[None, :, None]
        gx, gy = np.broadcast_arrays(gx, gy)
        px, py = gx.ravel(), gy.ravel()
        points = np.column_stack([px, py])
        h, lab = (a.reshape(gx.shape) for a in height_and_label(self.field, points))
        free = (self.grids.region_at(px, py) < 0).reshape(gx.shape)
        axes = (1, 2)
        h_hi = np.where(free, h, -np.inf).max(axis=axes)
        h_lo = np.where(free, h, np.inf).min(axis=axes)
        l_hi = np.where(free, lab, np.iinfo(np.int32).min).max(axis=axes)
        l_lo = np.where(free, lab, np.iinfo(np.int32).max).min(axis=axes)
        uniform = free.any(axis=axes) & (h_hi - h_lo <= _ON_SURFACE_MM) & (l_hi == l_lo)
        self.state[ty, tx] = np.where(uniform, self._UNIFORM, self._MIXED)
        self.height[ty, tx] = np.where(uniform, h_hi, 0.0)
        self.label[ty, tx] = np.where(uniform, l_hi, 0)
        self.top[ty, tx] = h.max(axis=axes)
        self._raise_to_blocks(ty, tx)
        self._around = None

    def _raise_to_blocks(self, ty: IntArray, tx: IntArray) -> None:
        """Raises the top of new tiles to every detail block overlapping them."""
        g = self.grids
        for i in range(len(g.regions)):
            x0 = math.floor(g.xmin[i] / self.tile) - self.ix0
            x1 = math.floor(g.xmax[i] / self.tile) - self.ix0
            y0 = math.floor(g.ymin[i] / self.tile) - self.iy0
            y1 = math.floor(g.ymax[i] / self.tile) - self.iy0
            hit = (tx >= x0) & (tx <= x1) & (ty >= y0) & (ty <= y1)
            self.top[ty[hit], tx[hit]] = np.maximum(self.top[ty[hit], tx[hit]], g.zmax[i])


class FieldCache:
    """Per-field data kept between renderings: detail grids and coarse tiles.

    Args:
        field: The height field.
        settings: Ray-casting settings the grids depend on.
    """

    def __init__(self, field: HeightField, settings: RayCastSettings) -> None:
        self.field = field
        self.settings = settings
        self.grids = DetailGrids(field, settings)
        self.tiles = CoarseTiles(field, self.grids)
        # Ray casts grow the tiles, so renderings of one field take turns.
        self.lock = threading.Lock()

    def matches(self, field: HeightField, settings: RayCastSettings) -> bool:
        """True when this cache was built for ``field`` with ``settings``."""
        return (
            self.field is field
            and self.settings == settings
            and tuple(field.detail_regions()) == self.grids.regions
        )


_CACHE: OrderedDict[int, FieldCache] = OrderedDict()
_CACHE_SIZE = 8
_CACHE_LOCK = threading.Lock()


def field_cache(field: HeightField, settings: RayCastSettings) -> FieldCache:
    """The cached detail grids of a field, built on first use.

    The cache assumes a field does not change while its detail regions stay the same;
    a field that changes its surface must be a new object or call :func:`clear_cache`.

    Args:
        field: The height field.
        settings: Ray-casting settings the grids depend on.

    Returns:
        The field's cache.
    """
    key = id(field)
    with _CACHE_LOCK:
        entry = _CACHE.get(key)
        if entry is None or not entry.matches(field, settings):
            entry = FieldCache(field, settings)
            _CACHE[key] = entry
        _CACHE.move_to_end(key)
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
        return entry


def clear_cache() -> None:
    """Forgets every cached field."""
    with _CACHE_LOCK:
        _CACHE.clear()


class _RayCaster:
    """Casts one bundle of rays from a common origin into one field."""

    def __init__(
        self,
        cache: FieldCache,
        origin: FloatArray,
        directions: FloatArray,
        settings: RayCastSettings,
        rad_per_px: float,
    ) -> None:
        self.field = cache.field
        self.grids = cache.grids
        self.tiles = cache.tiles
        self.o = origin
        self.d = directions
        # Separate contiguous components: gathering rows of an (N, 3) array is far slower.
        self.dx = np.ascontiguousarray(directions[:, 0])
        self.dy = np.ascontiguousarray(directions[:, 1])
        self.dz = np.ascontiguousarray(directions[:, 2])
        self.settings = settings
        self.rad_per_px = rad_per_px
        n = len(directions)
        self.dxy = np.maximum(np.hypot(directions[:, 0], directions[:, 1]), 1e-12)
        self.t_hit = np.full(n, np.nan)
        self.labels = np.full(n, LABEL_NONE, dtype=np.int32)
        self.normals = np.zeros((n, 3))

    # --- height and label queries -------------------------------------------------------

    def _points(self, ids: IntArray, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        o = self.o
        return o[0] + t * self.dx[ids], o[1] + t * self.dy[ids], o[2] + t * self.dz[ids]

    def _field_height(self, x: FloatArray, y: FloatArray) -> FloatArray:
        if x.size == 0:
            return np.zeros(0)
        return self.tiles.query(x, y, want_label=False)[0]

    def _coarse_height(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """Field height with every detail region raised to a solid block at its zmax."""
        return self._coarse_probe(x, y)[0]

    def _coarse_probe(
        self,
        x: FloatArray,
        y: FloatArray,
        located: tuple[IntArray, NDArray[np.bool_]] | None = None,
    ) -> tuple[FloatArray, IntArray]:
        """:meth:`_coarse_height` and the region under each point (-1 for none)."""
        region = self.grids.region_at(x, y)
        inside = region >= 0
        if not inside.any():
            return self.tiles.query(x, y, want_label=False, located=located)[0], region
        h = np.empty(x.shape)
        h[inside] = self.grids.zmax[region[inside]]
        out = ~inside
        if out.any():
            sub = None if located is None else (located[0][out], located[1][out])
            h[out] = self.tiles.query(x[out], y[out], want_label=False, located=sub)[0]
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
            labels = self.tiles.query(x[~inside], y[~inside], want_label=True)[1]
            assert labels is not None
            out[~inside] = labels
        return out

    # --- the cast --------------------------------------------------------------------------

    def run(self) -> RayHits:
        zmin, zmax = (float(v) for v in self.field.z_range)
        dz = self.dz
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
        self._prepare_tiles(ids, t_lo[ids], t_hi[ids])
        t = t_lo[ids]
        prev_t = np.full(ids.shape, np.nan)
        prev_h = np.full(ids.shape, np.nan)
        for _ in range(_MAX_ROUNDS):
            if ids.size == 0:
                break
            ids, t, prev_t, prev_h = self._coarse_march(ids, t, prev_t, prev_h)
        return RayHits(t=self.t_hit, labels=self.labels, normals=self.normals)

    def _prepare_tiles(self, ids: IntArray, t_lo: FloatArray, t_hi: FloatArray) -> None:
        """Builds the coarse tiles under the rays' slab segments, if that area is modest.

        With every tile around known, empty-space skipping works from the first step.
        """
        if ids.size == 0:
            return
        xs, ys = [], []
        for t in (t_lo, t_hi):
            x, y, _ = self._points(ids, t)
            xs.append(x)
            ys.append(y)
        x, y = np.concatenate(xs), np.concatenate(ys)
        margin = self.tiles.skip_mm
        x0, x1 = float(x.min()) - margin, float(x.max()) + margin
        y0, y1 = float(y.min()) - margin, float(y.max()) + margin
        if (x1 - x0) * (y1 - y0) <= _PREBUILD_TILES * self.tiles.tile**2:
            self.tiles.cover_box(x0, y0, x1, y1)

    def _coarse_march(
        self, ids: IntArray, t: FloatArray, prev_t: FloatArray, prev_h: FloatArray
    ) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
        """Marches rays on the coarse field until each hits, misses or enters a region.

        Returns:
            The rays that left a detail region without a hit, with their state, to march on.
        """
        coarse_step, skip_step = self.grids.coarse_step_mm, self.tiles.skip_mm
        found: list[tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray, IntArray]] = []
        while ids.size:
            x, y, z = self._points(ids, t)
            dz = self.dz[ids]
            # Above everything within skip_step around: jump to that height in one step,
            # without asking the field. The bound then stands in for the height under the
            # ray, which keeps the flat-face test of a landing exact.
            index, cached = self.tiles.locate(x, y)
            h = self.tiles.highest_around(index, cached)
            skip = z > h + _ON_SURFACE_MM
            probe = np.flatnonzero(~skip)
            region = np.full(ids.shape, -1, dtype=np.int64)
            h[probe], region[probe] = self._coarse_probe(
                x[probe], y[probe], (index[probe], cached[probe])
            )
            below = z <= h + _ON_SURFACE_MM
            if below.any():
                first = np.isnan(prev_t[below])
                ta = np.where(first, t[below], prev_t[below])
                ha = np.where(first, h[below], prev_h[below])
                found.append((ids[below], ta, t[below], ha, h[below], region[below]))
            keep = ~below & (t < self.t_hi[ids])
            ids, t, h, dz, skip = ids[keep], t[keep], h[keep], dz[keep], skip[keep]
            t_next = t + np.where(skip, skip_step, coarse_step) / self.dxy[ids]
            with np.errstate(divide="ignore", invalid="ignore"):
                t_plane = np.where(dz < 0, (h - self.o[2]) / dz, np.inf)
            t_next = np.minimum(np.minimum(t_next, t_plane), self.t_hi[ids])
            prev_t, prev_h, t = t, h, np.maximum(t_next, t)
        if not found:
            return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros(0)
        ids, ta, tb, ha, hb, region = (np.concatenate(parts) for parts in zip(*found, strict=True))

        # A step that ends inside a detail block needs no bisection on the block's walls:
        # the block is entered where its box says, unless the ray was below the surface
        # just before that entry (a coarse wall in front of the block).
        boxed = np.flatnonzero(region >= 0)
        t_entry, _ = self._box_interval(ids[boxed], region[boxed], ta[boxed])
        t_before = t_entry - 1e-6 * np.maximum(t_entry, 1.0)
        x, y, z = self._points(ids[boxed], t_before)
        h_before = self._coarse_height(x, y)
        blocked = (t_before > ta[boxed]) & (z <= h_before + _ON_SURFACE_MM)
        direct = np.zeros(ids.shape, dtype=bool)
        direct[boxed[~blocked]] = True
        tb[boxed[blocked]] = t_before[blocked]
        hb[boxed[blocked]] = h_before[blocked]
        # ``boxed`` is sorted, so ``direct`` selects the same rays in the same order.
        fine_ids, fine_region, fine_t = ids[direct], region[direct], ta[direct]
        fine_prev_t, fine_prev_h = t_before[~blocked], h_before[~blocked]

        def coarse(sel: IntArray, x: FloatArray, y: FloatArray) -> FloatArray:
            return self._coarse_height(x, y)

        rest = ~direct
        ids, ta, tb, ha, hb = ids[rest], ta[rest], tb[rest], ha[rest], hb[rest]
        region = region[rest]
        tb_found = tb.copy()
        ta, tb, ha, hb, wall = self._refine(ids, ta, tb, ha, hb, coarse)
        moved = np.flatnonzero(tb != tb_found)
        x, y, _ = self._points(ids[moved], tb[moved])
        region[moved] = self.grids.region_at(x, y)
        into_region = region >= 0
        done = ~into_region
        self._record(ids[done], ta[done], tb[done], wall[done], region[done])
        return self._fine_march(
            np.concatenate([fine_ids, ids[into_region]]),
            np.concatenate([fine_region, region[into_region]]),
            np.concatenate([fine_t, ta[into_region]]),
            np.concatenate([fine_prev_t, ta[into_region]]),
            np.concatenate([fine_prev_h, ha[into_region]]),
        )

    def _box_interval(
        self, ids: IntArray, region: IntArray, t_from: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Ray parameters where each ray enters and leaves its region's box, from ``t_from`` on."""
        g = self.grids
        o = self.o
        t_in = t_from.copy()
        t_out = self.t_hi[ids].copy()
        for origin, d, lo_b, hi_b in (
            (o[0], self.dx[ids], g.xmin[region], g.xmax[region]),
            (o[1], self.dy[ids], g.ymin[region], g.ymax[region]),
            (o[2], self.dz[ids], g.zmin[region], g.zmax[region]),
        ):
            with np.errstate(divide="ignore", invalid="ignore"):
                a, b = (lo_b - origin) / d, (hi_b - origin) / d
            moving = d != 0
            t_in = np.where(moving, np.maximum(t_in, np.minimum(a, b)), t_in)
            t_out = np.where(moving, np.minimum(t_out, np.maximum(a, b)), t_out)
        return np.minimum(t_in, t_out), t_out

    def _fine_march(
        self,
        ids: IntArray,
        region: IntArray,
        t_start: FloatArray,
        prev_t: FloatArray,
        prev_h: FloatArray,
    ) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
        """Marches rays inside one detail region each, on its cached grid.

        Args:
            ids: Rays.
            region: Region of each ray.
            t_start: Where to start; the march begins at the region's box from there on.
            prev_t: Last point known above the surface, before the box.
            prev_h: Surface height (or an upper bound of it) at ``prev_t``.

        Returns:
            Rays that left their region without a hit, with the state to resume coarsely.
        """
        g = self.grids
        t_in, t_out = self._box_interval(ids, region, t_start)
        footprint = self.settings.fine_step_px * self.rad_per_px * np.maximum(t_in, 1.0)
        length = np.sqrt(self.dx[ids] ** 2 + self.dy[ids] ** 2 + self.dz[ids] ** 2)
        step_t = np.maximum(g.res[region], footprint * length) / self.dxy[ids]

        region_of = np.full(len(self.d), -1, dtype=np.int64)
        region_of[ids] = region

        def fine_height(sel: IntArray, x: FloatArray, y: FloatArray) -> FloatArray:
            return g.height[g.cell_index(region_of[sel], x, y)]

        t, t_end, step = t_in, t_out, step_t
        found: list[tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray]] = []
        leaving: list[tuple[IntArray, FloatArray, FloatArray]] = []
        while ids.size:
            x, y, z = self._points(ids, t)
            h = fine_height(ids, x, y)
            below = z <= h + _ON_SURFACE_MM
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
            dz = self.dz[ids]
            with np.errstate(divide="ignore", invalid="ignore"):
                t_plane = np.where(dz < 0, (h - self.o[2]) / dz, np.inf)
            t_next = np.minimum(np.minimum(t + step, t_plane), t_end)
            prev_t, prev_h, t = t, h, np.maximum(t_next, t)
        if found:
            f_ids, ta, tb, ha, hb = (np.concatenate(parts) for parts in zip(*found, strict=True))
            ta, tb, ha, hb, wall = self._refine(f_ids, ta, tb, ha, hb, fine_height)
            self._record(f_ids, ta, tb, wall, region_of[f_ids])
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
        dz = self.dz[ids]
        with np.errstate(divide="ignore", invalid="ignore"):
            t_plane = np.where(dz != 0, (hb - self.o[2]) / dz, tb)
        flat = (t_plane >= ta - 1e-9) & (t_plane <= tb + 1e-9) & (np.abs(hb - ha) <= _WALL_STEP_MM)
        check = np.flatnonzero(flat & (np.abs(t_plane - tb) > _BISECT_TOL_MM))
        if check.size:
            x, y, _ = self._points(ids[check], t_plane[check])
            h_plane = height(ids[check], x, y)
            flat[check] = np.abs(h_plane - hb[check]) <= _WALL_STEP_MM
        ta, tb = ta.copy(), tb.copy()
        tb[flat] = np.clip(t_plane[flat], ta[flat], tb[flat])
        ta[flat] = tb[flat]
        open_ = np.flatnonzero(~flat & (tb - ta > _BISECT_TOL_MM))
        if open_.size:
            longest = float((tb[open_] - ta[open_]).max())
            for _ in range(max(1, math.ceil(math.log2(longest / _BISECT_TOL_MM)))):
                tm = 0.5 * (ta[open_] + tb[open_])
                x, y, z = self._points(ids[open_], tm)
                hm = height(ids[open_], x, y)
                below = z <= hm + _ON_SURFACE_MM
                tb[open_] = np.where(below, tm, tb[open_])
                hb[open_] = np.where(below, hm, hb[open_])
                ta[open_] = np.where(below, ta[open_], tm)
                ha[open_] = np.where(below, ha[open_], hm)
        wall = ~flat & (hb - ha > _WALL_STEP_MM)
        return ta, tb, ha, hb, wall

    def _record(
        self,
        ids: IntArray,
        ta: FloatArray,
        tb: FloatArray,
        wall: NDArray[np.bool_],
        region: IntArray | None = None,
    ) -> None:
        """Stores depth, label and normal of converged hits.

        ``region`` is the region under each hit when known (-1 for none). Hits found by a
        fine march take their label from the same grid cell that decided the hit, so a hit
        on a region's boundary stays consistent.
        """
        if ids.size == 0:
            return
        xb, yb, _ = self._points(ids, tb)
        if region is None:
            labels = self._true_label(xb, yb)
        else:
            labels = np.empty(ids.shape, dtype=np.int32)
            inside = region >= 0
            cells = self.grids.cell_index(region[inside], xb[inside], yb[inside])
            labels[inside] = self.grids.label[cells]
            outside = ~inside
            if outside.any():
                tile_labels = self.tiles.query(xb[outside], yb[outside], want_label=True)[1]
                assert tile_labels is not None
                labels[outside] = tile_labels
        normals = np.zeros((ids.size, 3))
        normals[:, 2] = 1.0
        w = np.flatnonzero(wall)
        if w.size:
            xa, ya, _ = self._points(ids[w], ta[w])
            lower = self._true_label(xa, ya)
            labels[w] = np.where(lower >= LABEL_HOLE_BASE, lower, labels[w])
            normals[w] = self._wall_normals(xb[w], yb[w], self.d[ids[w]])
        self.t_hit[ids] = tb
        self.labels[ids] = labels
        self.normals[ids] = normals

    def _wall_normals(self, x: FloatArray, y: FloatArray, directions: FloatArray) -> FloatArray:
        """Horizontal normals of walls from the field's height gradient, facing the ray."""
        e = _NORMAL_PROBE_MM
        stacked_x = np.concatenate([x + e, x - e, x, x])
        stacked_y = np.concatenate([y, y, y + e, y - e])
        h = self._true_height(stacked_x, stacked_y).reshape(4, -1)
        n = np.zeros((x.size, 3))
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


def camera_rays(
    intrinsics: CameraIntrinsics, T_world_camera: FloatArray
) -> tuple[FloatArray, FloatArray]:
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
    cache = field_cache(field, settings)
    with cache.lock:
        return _RayCaster(
            cache, np.asarray(origin, float), np.asarray(directions, float), settings, rad_per_px
        ).run()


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
    # Products written out: a BLAS matrix-vector call on a tall array is much slower when
    # OpenBLAS threads compete for busy cores.
    light = lighting.unit_direction()
    n = hits.normals
    lambert = np.maximum(n[:, 0] * light[0] + n[:, 1] * light[1] + n[:, 2] * light[2], 0.0)
    brightness = np.where(hits.hit, lighting.ambient + lighting.diffuse * lambert, 1.0)
    in_hole = np.flatnonzero(hits.labels >= LABEL_HOLE_BASE)
    hole_labels = hits.labels[in_hole]
    z = origin[2] + hits.t[in_hole] * directions[in_hole, 2]
    for label in np.unique(hole_labels):
        rim = grids.rim_height(int(label))
        if rim is None:
            continue
        sel = hole_labels == label
        below_rim = np.clip((rim - z[sel]) / palette.cavity_depth_mm, 0.0, 1.0)
        brightness[in_hole[sel]] *= 1.0 - (1.0 - palette.cavity_floor) * below_rim
    tint = np.asarray(lighting.tint, dtype=np.float32) * 255.0
    colour = albedo * (brightness.astype(np.float32)[:, None] * tint)
    return np.clip(np.rint(colour), 0, 255).astype(np.uint8)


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
        raise InputError(
            f"render: intrinsics must be CameraIntrinsics, got {type(intrinsics).__name__}"
        )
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
    cache = field_cache(field, settings)
    rad_per_px = 1.0 / math.sqrt(intrinsics.fx * intrinsics.fy)
    with cache.lock:
        hits = _RayCaster(cache, origin, directions, settings, rad_per_px).run()
    h, w = intrinsics.height, intrinsics.width
    rgb = shade(hits, directions, cache.grids, origin, lighting, palette or Palette()).reshape(
        h, w, 3
    )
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
