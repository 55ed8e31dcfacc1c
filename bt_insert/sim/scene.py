"""Simulated scenes: a table, a raised plate with holes, and low clutter.

A :class:`Scene` is the simulator's ground truth and implements the
:class:`~bt_insert.sim.heightfield.HeightField` protocol that the renderer ray-casts and
the contact model collides with. Scenes load from YAML files
(:mod:`bt_insert.sim.scene_file`); outlines are polygons in millimetres, so a new
connector needs a new file, not new code.

Frames: the world has z up and the table top at ``table_z``. Each hole has its own frame
with the origin on the plate top at the opening's area centroid, z up, and x along the
hole's canonical (long) axis; outlines and features are given in that frame.

Pegs are defined apart from holes (:mod:`bt_insert.sim.peg`): a scene holds the plugs of
its file, each naming the holes it mates, and for every hole no plug mates, that hole's
negative. Holes of the same shape mate the same pegs, so a peg may have several mates.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bt_insert import geometry
from bt_insert.errors import InputError
from bt_insert.geometry import FloatArray
from bt_insert.sim import shapes
from bt_insert.sim.heightfield import (
    LABEL_CLUTTER,
    LABEL_HOLE_BASE,
    LABEL_PLATE,
    LABEL_TABLE,
    DetailRegion,
)
from bt_insert.sim.peg import PegSpec, peg_for

SYMMETRY_MISMATCH = 0.005
"""Largest fraction of a hole's area allowed to change under a rotation it is symmetric to."""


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
            ``depth_mm``; it may reach outside the main outline. ``opening``: a cavity like
            a slot that stands apart from the main outline (the other blade slots of a
            mains socket).
        outline_mm: ``(N, 2)`` counter-clockwise polygon.
        depth_mm: Depth of the feature's top face (solid) or floor (slot) below the plate top.
    """

    name: str
    kind: Literal["solid", "slot", "opening"]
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
        seating_force_n: Force that pushes a mating peg through the last
            ``seating_travel_mm`` before it seats (the receptacle's spring contacts and
            detents); 0 for a plain fit.
        seating_travel_mm: Travel over which the seating force acts.
        symmetry: Rotational period in radians derived from the shape: ``2 pi`` for a
            keyed hole, ``pi`` for a rectangle or a stadium, ``0`` for a round hole.
    """

    name: str
    outline_mm: FloatArray
    depth_mm: float
    features: tuple[FeatureSpec, ...] = ()
    clearance_mm: float = 0.2
    chamfer_mm: float = 0.35
    seating_force_n: float = 0.0
    seating_travel_mm: float = 1.5
    symmetry: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "symmetry", rotational_period(self))

    @property
    def solids(self) -> tuple[FeatureSpec, ...]:
        """The solid features."""
        return tuple(f for f in self.features if f.kind == "solid")

    @property
    def slots(self) -> tuple[FeatureSpec, ...]:
        """The cavities besides the outline: slots and separate openings."""
        return tuple(f for f in self.features if f.kind != "solid")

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
    def capture_mm(self) -> float:
        """How far off centre a peg still drops in: the clearance plus the chamfer."""
        return self.clearance_mm + self.chamfer_mm

    @property
    def capture_yaw_deg(self) -> float:
        """The yaw error the lead-in can turn a peg by at most: the capture at the radius."""
        return math.degrees(math.atan2(self.capture_mm, self.radius))

    @cached_property
    def opening_centroid(self) -> FloatArray:
        """Area centroid of the opening (outline and slots), hole frame: where perception's
        centroid of the opening's mask lands."""
        return shapes.union_centroid(self.cavities)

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

    def same_shape(self, other: HoleSpec) -> bool:
        """Whether another hole has this one's shape (its name and seating aside).

        Args:
            other: The other hole.

        Returns:
            True when outline, depth, features, clearance and chamfer agree to 1 um.
        """

        def close(a: FloatArray, b: FloatArray) -> bool:
            return a.shape == b.shape and bool(np.allclose(a, b, atol=1e-3))

        return (
            close(self.outline_mm, other.outline_mm)
            and abs(self.depth_mm - other.depth_mm) <= 1e-3
            and abs(self.clearance_mm - other.clearance_mm) <= 1e-6
            and abs(self.chamfer_mm - other.chamfer_mm) <= 1e-6
            and len(self.features) == len(other.features)
            and all(
                f.kind == g.kind
                and abs(f.depth_mm - g.depth_mm) <= 1e-3
                and close(f.outline_mm, g.outline_mm)
                for f, g in zip(self.features, other.features, strict=True)
            )
        )


def rotational_period(hole: HoleSpec, samples: int = 3000) -> float:
    """Smallest rotation that maps a hole's depth profile onto itself.

    Args:
        hole: The hole.
        samples: Number of random points in the bounding disc.

    Returns:
        The period in radians (see :func:`profile_period`).
    """
    r = max(float(np.linalg.norm(c, axis=1).max()) for c in hole.cavities)
    return profile_period(hole.depth_at, r, samples)


def profile_period(
    profile: Callable[[FloatArray], FloatArray], radius: float, samples: int = 3000
) -> float:
    """Smallest rotation about the origin that maps a profile onto itself.

    Compares the profile at seeded random points with the profile at the same points
    rotated; a rotation counts as a symmetry when under :data:`SYMMETRY_MISMATCH` of the
    covered area changes. A profile symmetric under rotations that are not multiples of
    any ``2 pi / n`` up to 12 is round. Points outside the shape carry NaN or 0.

    Args:
        profile: Values at ``(N, 2)`` points (a hole's depth, a peg's face heights).
        radius: Radius of the disc the shape lies in.
        samples: Number of random points in the disc.

    Returns:
        The period in radians: ``2 pi / n`` for the largest matching ``n`` in 1..12, or 0
        for a round shape.
    """
    rng = np.random.default_rng(12345)
    r = radius * np.sqrt(rng.random(samples))
    angle = rng.random(samples) * 2.0 * math.pi
    pts = np.column_stack([r * np.cos(angle), r * np.sin(angle)])

    def values(points: FloatArray) -> FloatArray:
        v = np.asarray(profile(points), dtype=float)
        return np.where(np.isfinite(v), v, -1.0)

    base = values(pts)
    covered = np.count_nonzero(base != 0.0)

    def symmetric_under(turn: float) -> bool:
        rotated = values(shapes.rotate(pts, turn))
        changed = np.count_nonzero(np.abs(rotated - base) > 1e-9)
        return bool(changed <= SYMMETRY_MISMATCH * covered)

    # Irrational-looking turns: only a round profile survives all three.
    if all(symmetric_under(t) for t in (0.5123, 1.7311, 2.9017)):
        return 0.0
    for n in range(12, 1, -1):
        if symmetric_under(2.0 * math.pi / n):
            return 2.0 * math.pi / n
    return 2.0 * math.pi


def yaw_error_deg(peg_yaw: float, hole_yaw: float, symmetry: float) -> float:
    """Distance of a peg yaw from the nearest yaw that mates a hole.

    Args:
        peg_yaw: World yaw of the peg frame, radians.
        hole_yaw: World yaw of the hole frame, radians.
        symmetry: Rotational period of the hole, radians (0 = round, 2 pi = keyed).

    Returns:
        The error in degrees, in [0, 180]; always 0 for a round hole.
    """
    if symmetry <= 0.0:
        return 0.0
    offset = math.remainder(peg_yaw - hole_yaw, symmetry)
    return abs(math.degrees(offset))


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

    def yaw_error_deg(self, peg_yaw: float) -> float:
        """Distance of a peg yaw from the nearest yaw that mates this hole.

        Args:
            peg_yaw: World yaw of the peg frame, radians.

        Returns:
            The error in degrees, in [0, 180]; always 0 for a round hole.
        """
        return yaw_error_deg(peg_yaw, self.yaw, self.spec.symmetry)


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
        plugs: Pegs defined apart from the holes (the scene file's ``pegs``).
    """

    name: str
    table_z: float
    plate: Plate
    holes: tuple[PlacedHole, ...]
    clutter: tuple[ClutterItem, ...] = ()
    seed: int = 0
    plugs: tuple[PegSpec, ...] = ()

    @cached_property
    def pegs(self) -> tuple[PegSpec, ...]:
        """Every peg that can be held: the plugs, then the negative of each hole no plug
        mates, which mates every hole of its shape."""
        mated = {name for plug in self.plugs for name in plug.mates}
        negatives = []
        for hole in self.holes:
            if hole.name in mated:
                continue
            twins = tuple(h.name for h in self.holes if h.spec.same_shape(hole.spec))
            negatives.append(replace(peg_for(hole.spec), mates=twins))
        return (*self.plugs, *negatives)

    def peg(self, name: str) -> PegSpec:
        """The peg called ``name``, or the plug that mates the hole called ``name``.

        Args:
            name: Peg name, or the name of a hole mated by exactly one plug.

        Returns:
            The peg.

        Raises:
            InputError: If there is no such peg.
        """
        for peg in self.pegs:
            if peg.name == name:
                return peg
        mating = [p for p in self.plugs if name in p.mates]
        if len(mating) == 1:
            return mating[0]
        names = ", ".join(p.name for p in self.pegs)
        raise InputError(f"scene {self.name!r} has no peg {name!r} (pegs: {names})")

    def mating_holes(self, peg: PegSpec) -> tuple[PlacedHole, ...]:
        """The holes a peg seats in.

        Args:
            peg: A peg of this scene.

        Returns:
            The holes named in ``peg.mates``, in scene order (empty for a decoy).
        """
        return tuple(h for h in self.holes if h.name in peg.mates)

    @cached_property
    def _hole_boxes(self) -> FloatArray:
        # World AABB of every hole opening, for culling query points.
        boxes = []
        for hole in self.holes:
            pts = hole.to_world(np.vstack(hole.spec.cavities))
            boxes.append([*pts.min(axis=0), *pts.max(axis=0)])
        return np.asarray(boxes, dtype=float).reshape(-1, 4)

    def hole_at(self, xy: ArrayLike, margin_mm: float) -> PlacedHole | None:
        """The hole a point is aimed at.

        Args:
            xy: World point, mm.
            margin_mm: How far outside a hole's radius the point may lie.

        Returns:
            The nearest hole whose radius plus ``margin_mm`` reaches the point, or None.
        """
        p = np.asarray(xy, dtype=float).reshape(-1)[:2]
        best, best_distance = None, math.inf
        for hole in self.holes:
            distance = float(np.hypot(*(p - hole.xy)))
            if distance < best_distance and distance <= hole.spec.radius + margin_mm:
                best, best_distance = hole, distance
        return best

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
