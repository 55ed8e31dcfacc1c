"""Simulated scenes: a table, a raised plate with holes, and low clutter.

A :class:`Scene` is the simulator's ground truth and implements the
:class:`~bt_insert.sim.heightfield.HeightField` protocol that the renderer ray-casts and
the contact model collides with. Scenes load from YAML files (see
``bt_insert/sim/scenes/*.yaml``); outlines are polygons in millimetres, so a new
connector needs a new file, not new code.

Frames: the world has z up and the table top at ``table_z``. Each hole has its own frame
with the origin on the plate top at the opening's area centroid, z up, and x along the
hole's canonical (long) axis; outlines and features are given in that frame.

Scene file keys (unknown keys are errors; lengths in mm, angles in degrees)::

    name, description, table_z_mm
    plate: {size_mm: [w, h], top_z_mm, placement: {xy_mm, yaw_deg,
            randomize: {x_mm: [lo, hi], y_mm: [lo, hi], yaw_deg: [lo, hi]}}}
    defaults: {clearance_mm, chamfer_mm}
    holes: - {name, at: [x, y] (plate frame), yaw_deg, depth_mm, outline: SHAPE,
              clearance_mm, chamfer_mm,
              features: - {name, kind: solid | slot, depth_mm, outline: SHAPE}}
    clutter: - {name, outline: SHAPE, at: [x, y] (world), yaw_deg, height_mm}

    SHAPE = one of {rect: [w, h]}, {stadium: [w, h]}, {circle: diameter},
            {polygon: [[x, y], ...]}, {regular: {sides, circumradius, phase_deg}},
            {star: {points, outer, inner, phase_deg}}, plus optional rotate_deg and at.

Outlines are re-centred on the outline's area centroid (features move with it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, ValidationError, model_validator

from bt_insert import geometry
from bt_insert.config import format_validation_error
from bt_insert.errors import InputError
from bt_insert.sim import shapes
from bt_insert.sim.heightfield import (
    LABEL_CLUTTER,
    LABEL_HOLE_BASE,
    LABEL_PLATE,
    LABEL_TABLE,
    DetailRegion,
)

FloatArray = NDArray[np.float64]

SCENES_DIR = Path(__file__).parent / "scenes"
SYMMETRY_MISMATCH = 0.005
"""Largest fraction of a hole's area allowed to change under a rotation it is symmetric to."""
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
HOLE_EDGE_MARGIN_MM = 2.0
"""Least plate material between a hole and the plate edge."""


def _inverse_apply(T: FloatArray, xy: ArrayLike) -> FloatArray:
    """Maps world xy points into the frame ``T`` (a rotation about z plus a translation).

    Written out per column: a (N, 2) @ (2, 2) matmul is many times slower on large N.
    """
    P = np.asarray(xy, dtype=float).reshape(-1, 2)
    dx = P[:, 0] - T[0, 3]
    dy = P[:, 1] - T[1, 3]
    out = np.empty_like(P)
    out[:, 0] = T[0, 0] * dx + T[1, 0] * dy
    out[:, 1] = T[0, 1] * dx + T[1, 1] * dy
    return out


def _apply(T: FloatArray, xy: ArrayLike) -> FloatArray:
    """Maps points of the frame ``T`` (a rotation about z plus a translation) into the world."""
    P = np.asarray(xy, dtype=float).reshape(-1, 2)
    out = np.empty_like(P)
    out[:, 0] = T[0, 0] * P[:, 0] + T[0, 1] * P[:, 1] + T[0, 3]
    out[:, 1] = T[1, 0] * P[:, 0] + T[1, 1] * P[:, 1] + T[1, 3]
    return out


@dataclass(frozen=True, eq=False)
class FeatureSpec:
    """An internal feature of a hole, in the hole frame.

    Attributes:
        name: Feature name (``tongue``, ``latch``, ``pin``).
        kind: ``solid``: material rising from the hole floor up to ``depth_mm`` below the
            plate top. ``slot``: an extra cavity open from the plate top down to
            ``depth_mm``; it may reach outside the main outline.
        outline_mm: ``(N, 2)`` counter-clockwise polygon.
        depth_mm: Depth of the feature's top face (solid) or floor (slot) below the plate top.
    """

    name: str
    kind: Literal["solid", "slot"]
    outline_mm: FloatArray
    depth_mm: float


@dataclass(frozen=True, eq=False)
class HoleSpec:
    """The shape of one hole, independent of where it is placed.

    Attributes:
        name: Hole name, unique in a scene (``hdmi``, ``usb-a``).
        outline_mm: ``(N, 2)`` counter-clockwise opening in the hole frame, centred on
            its area centroid.
        depth_mm: Depth of the floor below the plate top.
        features: Internal solids and slots.
        clearance_mm: Gap between this hole and its mating peg on each side.
        chamfer_mm: Width of the 45 degree lead-in around the opening.
        symmetry: Rotational period in radians derived from the shape: ``2 pi`` for a
            keyed hole, ``pi`` for a rectangle or a stadium, ``0`` for a round hole.
    """

    name: str
    outline_mm: FloatArray
    depth_mm: float
    features: tuple[FeatureSpec, ...] = ()
    clearance_mm: float = 0.2
    chamfer_mm: float = 0.35
    symmetry: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "symmetry", rotational_period(self))

    @property
    def solids(self) -> tuple[FeatureSpec, ...]:
        """The solid features."""
        return tuple(f for f in self.features if f.kind == "solid")

    @property
    def slots(self) -> tuple[FeatureSpec, ...]:
        """The slot features."""
        return tuple(f for f in self.features if f.kind == "slot")

    @property
    def cavities(self) -> tuple[FloatArray, ...]:
        """Polygons open at the plate top: the outline and every slot."""
        return (self.outline_mm, *(s.outline_mm for s in self.slots))

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the opening including slots, hole frame."""
        pts = np.vstack(self.cavities)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    @cached_property
    def radius(self) -> float:
        """Distance from the hole origin to the farthest opening vertex."""
        return float(max(np.linalg.norm(c, axis=1).max() for c in self.cavities))

    @property
    def max_depth(self) -> float:
        """Deepest floor of the hole or its slots."""
        return max([self.depth_mm, *(s.depth_mm for s in self.slots)])

    def depth_at(self, xy: ArrayLike) -> FloatArray:
        """Depth of the top surface below the plate top at hole-frame points.

        Args:
            xy: ``(N, 2)`` points in the hole frame.

        Returns:
            ``(N,)`` depths in mm; 0 outside the opening (the plate top).
        """
        P = np.asarray(xy, dtype=float).reshape(-1, 2)
        depth = np.where(shapes.points_in_polygon(P, self.outline_mm), self.depth_mm, 0.0)
        for slot in self.slots:
            inside = shapes.points_in_polygon(P, slot.outline_mm)
            depth = np.where(inside, np.maximum(depth, slot.depth_mm), depth)
        for solid in self.solids:
            inside = shapes.points_in_polygon(P, solid.outline_mm)
            depth = np.where(inside, np.minimum(depth, solid.depth_mm), depth)
        return depth


def rotational_period(hole: HoleSpec, samples: int = 3000) -> float:
    """Smallest rotation that maps a hole's depth profile onto itself.

    Compares the depth at seeded random points with the depth at the same points rotated;
    a rotation counts as a symmetry when under :data:`SYMMETRY_MISMATCH` of the opening's
    area changes. A hole symmetric under rotations that are not multiples of any
    ``2 pi / n`` up to 12 is round.

    Args:
        hole: The hole.
        samples: Number of random points in the bounding disc.

    Returns:
        The period in radians: ``2 pi / n`` for the largest matching ``n`` in 1..12, or 0
        for a round hole.
    """
    rng = np.random.default_rng(12345)
    r = max(float(np.linalg.norm(c, axis=1).max()) for c in hole.cavities)
    radius = r * np.sqrt(rng.random(samples))
    angle = rng.random(samples) * 2.0 * math.pi
    pts = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    base = hole.depth_at(pts)
    in_hole = np.count_nonzero(base > 0.0)

    def symmetric_under(turn: float) -> bool:
        rotated = hole.depth_at(shapes.rotate(pts, turn))
        changed = np.count_nonzero(np.abs(rotated - base) > 1e-9)
        return bool(changed <= SYMMETRY_MISMATCH * in_hole)

    # Irrational-looking turns: only a round profile survives all three.
    if all(symmetric_under(t) for t in (0.5123, 1.7311, 2.9017)):
        return 0.0
    for n in range(12, 1, -1):
        if symmetric_under(2.0 * math.pi / n):
            return 2.0 * math.pi / n
    return 2.0 * math.pi


@dataclass(frozen=True, eq=False)
class PlacedHole:
    """A hole placed in the world.

    Attributes:
        index: Position in :attr:`Scene.holes`; its surfaces carry ``LABEL_HOLE_BASE + index``.
        spec: The hole's shape.
        T_world_hole: Hole frame in the world (origin on the plate top at the opening centroid).
    """

    index: int
    spec: HoleSpec
    T_world_hole: FloatArray

    @property
    def name(self) -> str:
        """The hole's name."""
        return self.spec.name

    @property
    def label(self) -> int:
        """Label of the surfaces inside this hole."""
        return LABEL_HOLE_BASE + self.index

    @property
    def xy(self) -> FloatArray:
        """World xy of the opening centroid."""
        return self.T_world_hole[:2, 3].copy()

    @property
    def yaw(self) -> float:
        """World yaw of the hole's x axis in radians."""
        return geometry.tool_yaw(self.T_world_hole)

    @property
    def top_z(self) -> float:
        """World z of the plate top at the opening."""
        return float(self.T_world_hole[2, 3])

    def to_hole(self, xy: ArrayLike) -> FloatArray:
        """Maps world xy points into the hole frame.

        Args:
            xy: ``(N, 2)`` world points.

        Returns:
            The points in the hole frame.
        """
        return _inverse_apply(self.T_world_hole, xy)

    def to_world(self, xy: ArrayLike) -> FloatArray:
        """Maps hole-frame xy points into the world.

        Args:
            xy: ``(N, 2)`` hole-frame points.

        Returns:
            World points.
        """
        return _apply(self.T_world_hole, xy)

    def world_outline(self) -> FloatArray:
        """The main outline in world xy."""
        return self.to_world(self.spec.outline_mm)


@dataclass(frozen=True, eq=False)
class Plate:
    """The raised rectangular plate the holes are cut into.

    Attributes:
        size_mm: Width (plate x) and height (plate y).
        top_z: World z of the top face.
        T_world_plate: Plate centre on the top face, z up.
    """

    size_mm: tuple[float, float]
    top_z: float
    T_world_plate: FloatArray

    def to_plate(self, xy: ArrayLike) -> FloatArray:
        """Maps world xy points into the plate frame.

        Args:
            xy: ``(N, 2)`` world points.

        Returns:
            Plate-frame points.
        """
        return _inverse_apply(self.T_world_plate, xy)

    def contains(self, xy: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """Which world points lie on the plate, at least ``margin`` inside its edge.

        Args:
            xy: ``(N, 2)`` world points.
            margin: Inset from the edge in mm.

        Returns:
            ``(N,)`` booleans.
        """
        P = np.asarray(xy, dtype=float).reshape(-1, 2)
        T = self.T_world_plate
        dx = P[:, 0] - T[0, 3]
        dy = P[:, 1] - T[1, 3]
        w, h = self.size_mm[0] / 2.0 - margin, self.size_mm[1] / 2.0 - margin
        inside = np.abs(T[0, 0] * dx + T[1, 0] * dy) <= w
        inside &= np.abs(T[0, 1] * dx + T[1, 1] * dy) <= h
        return inside

    def world_outline(self) -> FloatArray:
        """The plate rectangle in world xy."""
        return _apply(self.T_world_plate, shapes.rect(*self.size_mm))


@dataclass(frozen=True, eq=False)
class ClutterItem:
    """A low object on the table (below the detection height threshold).

    Attributes:
        name: Item name.
        outline_mm: ``(N, 2)`` world xy polygon.
        top_z: World z of its flat top.
    """

    name: str
    outline_mm: FloatArray
    top_z: float

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        """World ``(xmin, ymin, xmax, ymax)``."""
        return shapes.bounds(self.outline_mm)


@dataclass(frozen=True, eq=False)
class Scene:
    """A table, a plate with holes, and clutter, as a labelled height field.

    Attributes:
        name: Scene name.
        table_z: World z of the table top.
        plate: The plate.
        holes: Placed holes; ``holes[k].index == k``.
        clutter: Low objects on the table.
        seed: Seed the placement was drawn from.
    """

    name: str
    table_z: float
    plate: Plate
    holes: tuple[PlacedHole, ...]
    clutter: tuple[ClutterItem, ...] = ()
    seed: int = 0

    @cached_property
    def _hole_boxes(self) -> FloatArray:
        # World AABB of every hole opening, for culling query points.
        boxes = []
        for hole in self.holes:
            pts = hole.to_world(np.vstack(hole.spec.cavities))
            boxes.append([*pts.min(axis=0), *pts.max(axis=0)])
        return np.asarray(boxes, dtype=float).reshape(-1, 4)

    def hole(self, name: str) -> PlacedHole:
        """The hole called ``name``.

        Args:
            name: Hole name.

        Returns:
            The placed hole.

        Raises:
            InputError: If there is no such hole.
        """
        for hole in self.holes:
            if hole.name == name:
                return hole
        names = ", ".join(h.name for h in self.holes)
        raise InputError(f"scene {self.name!r} has no hole {name!r} (holes: {names})")

    def height_and_label(self, xy: ArrayLike) -> tuple[FloatArray, NDArray[np.int32]]:
        """Top surface height and label at world points in one pass.

        Args:
            xy: ``(N, 2)`` world points.

        Returns:
            ``(N,)`` heights in mm and ``(N,)`` labels.
        """
        Q = np.asarray(xy, dtype=float).reshape(-1, 2)
        z = np.full(len(Q), self.table_z)
        label = np.full(len(Q), LABEL_TABLE, dtype=np.int32)
        for item in self.clutter:
            x0, y0, x1, y1 = item.bounds
            near = np.flatnonzero(
                (Q[:, 0] >= x0) & (Q[:, 0] <= x1) & (Q[:, 1] >= y0) & (Q[:, 1] <= y1)
            )
            if near.size:
                hit = near[shapes.points_in_polygon(Q[near], item.outline_mm)]
                higher = hit[z[hit] < item.top_z]
                z[higher] = item.top_z
                label[higher] = LABEL_CLUTTER
        on_plate = np.flatnonzero(self.plate.contains(Q))
        if on_plate.size == 0:
            return z, label
        z[on_plate] = self.plate.top_z
        label[on_plate] = LABEL_PLATE
        P = Q[on_plate]
        boxes = self._hole_boxes
        for hole, (x0, y0, x1, y1) in zip(self.holes, boxes, strict=True):
            near = np.flatnonzero(
                (P[:, 0] >= x0) & (P[:, 0] <= x1) & (P[:, 1] >= y0) & (P[:, 1] <= y1)
            )
            if near.size == 0:
                continue
            depth = hole.spec.depth_at(hole.to_hole(P[near]))
            inside = depth > 0.0
            idx = on_plate[near[inside]]
            z[idx] = self.plate.top_z - depth[inside]
            label[idx] = hole.label
        return z, label

    def height(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """World z of the top surface at each of the ``(N, 2)`` world points."""
        return self.height_and_label(xy)[0]

    def label(self, xy: NDArray[np.float64]) -> NDArray[np.int32]:
        """Label of the top surface at each of the ``(N, 2)`` world points."""
        return self.height_and_label(xy)[1]

    @property
    def z_range(self) -> tuple[float, float]:
        """Lowest and highest surface z anywhere in the field."""
        lowest = min([self.table_z, *(self.plate.top_z - h.spec.max_depth for h in self.holes)])
        highest = max([self.plate.top_z, *(c.top_z for c in self.clutter)])
        return float(lowest), float(highest)

    def detail_regions(self) -> list[DetailRegion]:
        """One box per hole opening (slots included) and per clutter item."""
        regions = []
        for hole, (x0, y0, x1, y1) in zip(self.holes, self._hole_boxes, strict=True):
            zmin = self.plate.top_z - hole.spec.max_depth
            regions.append(DetailRegion(x0, y0, x1, y1, zmin, self.plate.top_z, hole.label))
        for item in self.clutter:
            x0, y0, x1, y1 = item.bounds
            regions.append(DetailRegion(x0, y0, x1, y1, self.table_z, item.top_z, LABEL_CLUTTER))
        return regions


# --- scene files -------------------------------------------------------------------------


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _RegularFile(_Strict):
    sides: int = Field(ge=3)
    circumradius: PositiveFloat
    phase_deg: float = 0.0


class _StarFile(_Strict):
    points: int = Field(ge=3)
    outer: PositiveFloat
    inner: PositiveFloat
    phase_deg: float = 90.0


class _ShapeFile(_Strict):
    """Exactly one of the shape keys, then an optional rotation and offset."""

    rect: tuple[PositiveFloat, PositiveFloat] | None = None
    stadium: tuple[PositiveFloat, PositiveFloat] | None = None
    circle: PositiveFloat | None = Field(None, description="diameter")
    polygon: list[tuple[float, float]] | None = None
    regular: _RegularFile | None = None
    star: _StarFile | None = None
    rotate_deg: float = 0.0
    at: tuple[float, float] = (0.0, 0.0)

    @model_validator(mode="after")
    def _one_shape(self) -> _ShapeFile:
        given = [
            k
            for k in ("rect", "stadium", "circle", "polygon", "regular", "star")
            if getattr(self, k) is not None
        ]
        if len(given) != 1:
            raise ValueError(
                "give exactly one of rect, stadium, circle, polygon, regular, star"
                + (f" (got {', '.join(given)})" if given else "")
            )
        return self

    def build(self) -> FloatArray:
        if self.rect is not None:
            poly = shapes.rect(*self.rect)
        elif self.stadium is not None:
            poly = shapes.stadium(*self.stadium)
        elif self.circle is not None:
            poly = shapes.circle(self.circle)
        elif self.polygon is not None:
            poly = np.asarray(self.polygon, dtype=float)
        elif self.regular is not None:
            r = self.regular
            poly = shapes.regular_polygon(r.sides, r.circumradius, math.radians(r.phase_deg))
        else:
            assert self.star is not None
            s = self.star
            poly = shapes.star(s.points, s.outer, s.inner, math.radians(s.phase_deg))
        return shapes.rotate(poly, math.radians(self.rotate_deg)) + np.asarray(self.at)


class _FeatureFile(_Strict):
    name: str
    kind: Literal["solid", "slot"]
    depth_mm: PositiveFloat
    outline: _ShapeFile


class _HoleFile(_Strict):
    name: str
    at: tuple[float, float] = Field(description="opening centroid in the plate frame")
    yaw_deg: float = 0.0
    depth_mm: PositiveFloat
    outline: _ShapeFile
    features: list[_FeatureFile] = []
    clearance_mm: float | None = Field(None, ge=0.1, le=0.3)
    chamfer_mm: float | None = Field(None, ge=0.0, le=2.0)


class _RandomizeFile(_Strict):
    x_mm: tuple[float, float] = (0.0, 0.0)
    y_mm: tuple[float, float] = (0.0, 0.0)
    yaw_deg: tuple[float, float] = (0.0, 0.0)

    @model_validator(mode="after")
    def _ordered(self) -> _RandomizeFile:
        for key in ("x_mm", "y_mm", "yaw_deg"):
            lo, hi = getattr(self, key)
            if lo > hi:
                raise ValueError(f"{key}: range [{lo}, {hi}] is reversed")
        return self


class _PlacementFile(_Strict):
    xy_mm: tuple[float, float] = (400.0, 0.0)
    yaw_deg: float = 0.0
    randomize: _RandomizeFile = Field(default_factory=_RandomizeFile)


class _PlateFile(_Strict):
    size_mm: tuple[PositiveFloat, PositiveFloat]
    top_z_mm: PositiveFloat
    placement: _PlacementFile = Field(default_factory=_PlacementFile)


class _DefaultsFile(_Strict):
    clearance_mm: float = Field(default=0.2, ge=0.1, le=0.3)
    chamfer_mm: float = Field(default=0.35, ge=0.0, le=2.0)


class _ClutterFile(_Strict):
    name: str
    outline: _ShapeFile
    at: tuple[float, float] = (0.0, 0.0)
    yaw_deg: float = 0.0
    height_mm: PositiveFloat


class _SceneFile(_Strict):
    name: str
    description: str = ""
    table_z_mm: float = 0.0
    plate: _PlateFile
    defaults: _DefaultsFile = Field(default_factory=_DefaultsFile)
    holes: list[_HoleFile] = Field(min_length=1)
    clutter: list[_ClutterFile] = []


def builtin_scene_names() -> list[str]:
    """Names of the scenes shipped with the package.

    Returns:
        Sorted scene names (file stems in ``bt_insert/sim/scenes``).
    """
    return sorted(p.stem for p in SCENES_DIR.glob("*.yaml"))


def load_scene(name_or_path: str | Path, seed: int = 0, randomize: bool = True) -> Scene:
    """Loads a built-in scene by name or a scene YAML file.

    Args:
        name_or_path: Built-in name (see :func:`builtin_scene_names`) or a file path.
        seed: Seed of the plate placement draw.
        randomize: Draw the placement from the file's ranges; False gives the nominal one.

    Returns:
        The scene.

    Raises:
        InputError: If the scene does not exist or the file is invalid; the message
            names the file and the key path.
    """
    text_name = str(name_or_path)
    path = (
        SCENES_DIR / f"{text_name}.yaml" if text_name in builtin_scene_names() else Path(text_name)
    )
    if not path.is_file():
        raise InputError(
            f"unknown scene {text_name!r}: neither a built-in "
            f"({', '.join(builtin_scene_names())}) nor a file"
        )
    try:
        # The C loader when present: same safe subset, ten times faster on polygon lists.
        data = yaml.load(path.read_text(encoding="utf-8"), Loader=_SAFE_LOADER)
    except yaml.YAMLError as error:
        raise InputError(f"{path}: not valid YAML: {error}") from None
    except OSError as error:
        raise InputError(f"{path}: cannot read: {error.strerror or error}") from None
    return scene_from_dict(data, source=str(path), seed=seed, randomize=randomize)


def scene_from_dict(
    data: Any, source: str = "<scene>", seed: int = 0, randomize: bool = True
) -> Scene:
    """Validates a parsed scene mapping and builds the scene.

    Args:
        data: Parsed YAML.
        source: Origin used in error messages.
        seed: Seed of the plate placement draw.
        randomize: Draw the placement from the ranges; False gives the nominal one.

    Returns:
        The scene.

    Raises:
        InputError: Naming ``source`` and the key path of the problem.
    """
    if not isinstance(data, dict):
        raise InputError(f"{source}: top level must be a mapping, got {type(data).__name__}")
    try:
        spec = _SceneFile.model_validate(data)
    except ValidationError as error:
        raise InputError(format_validation_error(error, source)) from None
    return _build_scene(spec, source, seed, randomize)


def _polygon(shape: _ShapeFile, where: str) -> FloatArray:
    try:
        poly = shapes.as_polygon(shape.build())
    except ValueError as error:
        raise InputError(f"{where}: {error}") from None
    if shapes.is_self_intersecting(poly):
        raise InputError(f"{where}: polygon is self-intersecting")
    if shapes.area(poly) < 1e-6:
        raise InputError(f"{where}: polygon has zero area")
    return shapes.ensure_ccw(poly)


def _build_hole(spec: _HoleFile, defaults: _DefaultsFile, where: str) -> HoleSpec:
    outline = _polygon(spec.outline, f"{where}.outline")
    offset = shapes.centroid(outline)
    features = []
    for j, f in enumerate(spec.features):
        fwhere = f"{where}.features.{j}"
        poly = _polygon(f.outline, f"{fwhere}.outline")
        if f.kind == "solid":
            if not shapes.polygon_inside(poly, outline):
                raise InputError(
                    f"{fwhere}.outline: solid feature {f.name!r} is not inside its hole outline"
                )
            if f.depth_mm >= spec.depth_mm:
                raise InputError(
                    f"{fwhere}.depth_mm: solid {f.name!r} top at {f.depth_mm} mm is not above the "
                    f"hole floor at {spec.depth_mm} mm"
                )
        elif not shapes.polygons_intersect(poly, outline):
            raise InputError(f"{fwhere}.outline: slot {f.name!r} does not touch its hole outline")
        features.append(FeatureSpec(f.name, f.kind, poly - offset, float(f.depth_mm)))
    hole = HoleSpec(
        name=spec.name,
        outline_mm=outline - offset,
        depth_mm=float(spec.depth_mm),
        features=tuple(features),
        clearance_mm=spec.clearance_mm if spec.clearance_mm is not None else defaults.clearance_mm,
        chamfer_mm=spec.chamfer_mm if spec.chamfer_mm is not None else defaults.chamfer_mm,
    )
    from bt_insert.sim.peg import peg_for

    try:
        peg_for(hole)
    except ValueError as error:
        raise InputError(f"{where}.clearance_mm: no mating peg: {error}") from None
    return hole


def _build_scene(spec: _SceneFile, source: str, seed: int, randomize: bool) -> Scene:
    plate_spec = spec.plate
    if plate_spec.top_z_mm <= spec.table_z_mm:
        raise InputError(f"{source}: plate.top_z_mm: must be above table_z_mm ({spec.table_z_mm})")
    rng = np.random.default_rng(seed)
    rnd = plate_spec.placement.randomize
    jitter = (
        np.array([rng.uniform(*rnd.x_mm), rng.uniform(*rnd.y_mm), rng.uniform(*rnd.yaw_deg)])
        if randomize
        else np.zeros(3)
    )
    px, py = plate_spec.placement.xy_mm
    plate_yaw = math.radians(plate_spec.placement.yaw_deg + jitter[2])
    T_world_plate = geometry.make_transform(
        geometry.rot_z(plate_yaw), [px + jitter[0], py + jitter[1], plate_spec.top_z_mm]
    )
    plate = Plate(
        (float(plate_spec.size_mm[0]), float(plate_spec.size_mm[1])),
        float(plate_spec.top_z_mm),
        T_world_plate,
    )

    names: dict[str, int] = {}
    placed: list[PlacedHole] = []
    footprints: list[list[FloatArray]] = []
    half = np.array(plate.size_mm) / 2.0 - HOLE_EDGE_MARGIN_MM
    for i, h in enumerate(spec.holes):
        where = f"{source}: holes.{i}"
        if h.name in names:
            raise InputError(
                f"{where}.name: duplicate hole name {h.name!r} (also holes.{names[h.name]})"
            )
        names[h.name] = i
        hole = _build_hole(h, spec.defaults, where)
        yaw = math.radians(h.yaw_deg)
        in_plate = [shapes.rotate(c, yaw) + np.asarray(h.at) for c in hole.cavities]
        pts = np.vstack(in_plate)
        if np.any(np.abs(pts) > half):
            raise InputError(
                f"{where}.at: hole {h.name!r} reaches within {HOLE_EDGE_MARGIN_MM} mm "
                "of the plate edge"
            )
        for j, other in enumerate(footprints):
            if any(shapes.polygons_intersect(a, b) for a in in_plate for b in other):
                raise InputError(
                    f"{where}: hole {h.name!r} overlaps holes.{j} ({spec.holes[j].name!r})"
                )
        footprints.append(in_plate)
        T_plate_hole = geometry.make_transform(geometry.rot_z(yaw), [h.at[0], h.at[1], 0.0])
        placed.append(PlacedHole(i, hole, T_world_plate @ T_plate_hole))

    clutter = []
    for i, c in enumerate(spec.clutter):
        where = f"{source}: clutter.{i}"
        if spec.table_z_mm + c.height_mm >= plate.top_z:
            raise InputError(f"{where}.height_mm: clutter must stay below the plate top")
        poly = _polygon(c.outline, f"{where}.outline")
        world = shapes.rotate(poly, math.radians(c.yaw_deg)) + np.asarray(c.at)
        clutter.append(ClutterItem(c.name, world, spec.table_z_mm + float(c.height_mm)))
    return Scene(spec.name, float(spec.table_z_mm), plate, tuple(placed), tuple(clutter), seed)
