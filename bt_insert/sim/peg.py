"""Pegs: the plug in the gripper, as a tip profile, and its tip as a height field for rendering.

A peg is described by its *profile*: the height of its lower face above the tip at every
point of its cross-section. Regions, composed in this order:

* the **body** (``outline_mm``): the mating part's cross-section (a plug's shell), its
  lower face at ``face_mm`` above the tip (0 unless pins stand out in front of it);
* **tabs**: material outside the body, set back by their height (an RJ45 latch lever);
* the **housing**: the overmould behind the mating part, outside the body and the tabs,
  its face at the mating length. It is larger than any opening it mates, so it stops the
  plug at the panel;
* **recesses**: cut up into the body by their height (a USB-A plug's tongue cavity, the
  bore of a DC barrel);
* **protrusions**: pins, blades and tongues standing out below the body face, their lower
  ends at their height (0 for the longest).

Two kinds of peg exist. A *plug* is defined in a scene file apart from the holes, with the
holes it mates (none for a decoy) and the depth it seats at. A hole without a plug gets its
*negative* (:func:`peg_for`): the outline shrunk by the clearance, solids as recesses grown
by it, slots as tabs shrunk by it, so seated at the floor it exactly mates the hole.

Footprint convention: a peg's coordinates are those of the hole frame of the hole it mates
(a decoy's are centred on its body). With the tool at ``tool_down_pose(x, y, z, psi)`` and
no grasp offset, the peg occupies its outline rotated by ``psi`` about ``(x, y)``, so it
mates hole ``k`` when ``psi`` equals the hole's world yaw modulo its symmetry. The tool
centre point is the centre of the tip face.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bt_insert.geometry import FloatArray
from bt_insert.sim import shapes
from bt_insert.sim.heightfield import LABEL_PEG, LABEL_TABLE, DetailRegion

if TYPE_CHECKING:
    from bt_insert.sim.scene import HoleSpec

RECESS_MARGIN_MM = 0.5
"""Extra recess depth so a seated peg bottoms on the hole floor, not on a solid's top."""
DEFAULT_LENGTH_MM = 25.0
"""Length of the peg shell above the tip, as seen by the peg camera."""
HOUSING_SAMPLE_SPACING_MM = 1.0
"""Contact samples along the housing outline: it only ever rests on the plate top."""


@dataclass(frozen=True, eq=False)
class PegFeature:
    """A region of a peg with its own lower face (a recess, a tab, a pin, the housing).

    Attributes:
        name: Feature name (for a negative peg, the hole feature it mates).
        outline_mm: ``(N, 2)`` counter-clockwise polygon in the peg frame.
        height_mm: Height of this region's lower face above the tip.
    """

    name: str
    outline_mm: FloatArray
    height_mm: float


@dataclass(frozen=True, eq=False)
class PegSpec:
    """A peg's tip geometry and what it mates.

    Attributes:
        name: Peg name, unique in a scene (a negative peg carries its hole's name).
        outline_mm: Body cross-section, counter-clockwise, in the peg frame.
        recesses: Regions cut up into the body.
        tabs: Regions added outside the body.
        protrusions: Pins, blades and tongues standing out in front of the body face.
        housing: The overmould behind the mating part, None when the body runs on.
        face_mm: Height of the body's lower face above the tip.
        symmetry: Rotational period of the profile (radians, 0 = round, ``2 pi`` keyed).
        length_mm: Length of the peg above the tip, as seen by the peg camera.
        mates: Names of the holes the peg seats in (any of them counts); empty for a decoy.
        seated_depth_mm: Depth of the tip below the plate top when the peg is seated in a
            mating hole (its insertion depth, a datasheet figure of the plug).
        description: Free text.
    """

    name: str
    outline_mm: FloatArray
    recesses: tuple[PegFeature, ...] = ()
    tabs: tuple[PegFeature, ...] = ()
    protrusions: tuple[PegFeature, ...] = ()
    housing: PegFeature | None = None
    face_mm: float = 0.0
    symmetry: float = 2.0 * math.pi
    length_mm: float = DEFAULT_LENGTH_MM
    mates: tuple[str, ...] = ()
    seated_depth_mm: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        heights = [self.face_mm, *(f.height_mm for f in self.features)]
        if min(heights) < 0.0 or not all(math.isfinite(h) for h in heights):
            raise ValueError(f"peg {self.name!r}: every face must be at or above the tip")
        if max(heights) >= self.length_mm:
            raise ValueError(
                f"peg {self.name!r}: length_mm {self.length_mm} must exceed its deepest face "
                f"({max(heights)} mm)"
            )

    @property
    def features(self) -> tuple[PegFeature, ...]:
        """Every region besides the body."""
        housing = () if self.housing is None else (self.housing,)
        return (*self.tabs, *housing, *self.recesses, *self.protrusions)

    @property
    def footprint(self) -> tuple[FloatArray, ...]:
        """Polygons whose union is the peg's cross-section: the body, tabs, pins, housing."""
        housing = () if self.housing is None else (self.housing.outline_mm,)
        return (
            self.outline_mm,
            *(t.outline_mm for t in self.tabs),
            *(p.outline_mm for p in self.protrusions),
            *housing,
        )

    @property
    def mating_footprint(self) -> tuple[FloatArray, ...]:
        """The footprint without the housing: what enters an opening."""
        return (
            self.outline_mm,
            *(t.outline_mm for t in self.tabs),
            *(p.outline_mm for p in self.protrusions),
        )

    @property
    def is_decoy(self) -> bool:
        """True when the peg mates no hole."""
        return not self.mates

    @cached_property
    def footprint_centroid(self) -> FloatArray:
        """Area centroid of the cross-section (body and tabs), peg frame: the centre of the
        tip silhouette a peg camera sees."""
        return shapes.union_centroid(self.footprint)

    @cached_property
    def radius(self) -> float:
        """Distance from the tool centre point to the farthest footprint vertex."""
        return float(max(np.linalg.norm(p, axis=1).max() for p in self.footprint))

    @cached_property
    def mating_radius(self) -> float:
        """Distance from the tool centre point to the farthest vertex that enters an opening."""
        return float(max(np.linalg.norm(p, axis=1).max() for p in self.mating_footprint))

    def profile(self, xy: ArrayLike) -> FloatArray:
        """Height of the peg's lower face above the tip at peg-frame points.

        Args:
            xy: ``(N, 2)`` points in the peg frame.

        Returns:
            ``(N,)`` heights in mm; NaN outside the footprint.
        """
        P = np.asarray(xy, dtype=float).reshape(-1, 2)
        body = shapes.points_in_polygon(P, self.outline_mm)
        out = np.where(body, self.face_mm, np.nan)
        for tab in self.tabs:
            inside = shapes.points_in_polygon(P, tab.outline_mm) & ~body
            out = np.where(inside, np.fmin(out, tab.height_mm), out)
        if self.housing is not None:
            inside = shapes.points_in_polygon(P, self.housing.outline_mm) & np.isnan(out)
            out = np.where(inside, self.housing.height_mm, out)
        for recess in self.recesses:
            inside = shapes.points_in_polygon(P, recess.outline_mm) & body
            out = np.where(inside, np.fmax(out, recess.height_mm), out)
        for pin in self.protrusions:
            inside = shapes.points_in_polygon(P, pin.outline_mm)
            out = np.where(inside, np.fmin(out, pin.height_mm), out)
        return out

    def contact_samples(self) -> tuple[FloatArray, FloatArray]:
        """Points that stand for the peg in the contact model, with their profiles.

        Boundary points of every region (moved a micrometre into the region they belong
        to, so their profile is unambiguous) catch any overhang of the rim; an interior
        grid catches features under the middle of the tip. The housing, which only ever
        rests on the plate, is sampled coarsely.

        Returns:
            ``(M, 2)`` peg-frame points and their ``(M,)`` profile heights (copies).
        """
        points, profile = self._samples
        return points.copy(), profile.copy()

    @cached_property
    def _samples(self) -> tuple[FloatArray, FloatArray]:
        rings = [shapes.offset_polygon(self.outline_mm, -1e-3)]
        solid = (*self.tabs, *self.protrusions)
        rings += [shapes.offset_polygon(f.outline_mm, -1e-3) for f in solid]
        rings += [shapes.offset_polygon(r.outline_mm, 1e-3) for r in self.recesses]
        rings += [shapes.offset_polygon(r.outline_mm, -1e-3) for r in self.recesses]
        perimeter = sum(_perimeter(r) for r in rings)
        spacing = max(0.3, perimeter / 250.0)
        parts = [shapes.resample_boundary(r, spacing) for r in rings]
        parts.append(_grid(np.vstack(self.mating_footprint), 60))
        if self.housing is not None:
            ring = shapes.offset_polygon(self.housing.outline_mm, -1e-3)
            parts.append(shapes.resample_boundary(ring, HOUSING_SAMPLE_SPACING_MM))
            parts.append(_grid(self.housing.outline_mm, 40))
        points = np.vstack(parts)
        profile = self.profile(points)
        keep = np.isfinite(profile)
        return points[keep], profile[keep]


def _perimeter(poly: FloatArray) -> float:
    return float(np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1).sum())


def _grid(points: FloatArray, cells: int) -> FloatArray:
    """About ``cells`` cell centres over the bounding box of ``points``, at least 0.5 mm apart."""
    x0, y0, x1, y1 = shapes.bounds(points)
    step = max(0.5, math.sqrt((x1 - x0) * (y1 - y0) / cells))
    gx = np.arange(x0 + step / 2, x1, step)
    gy = np.arange(y0 + step / 2, y1, step)
    return np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)


def peg_for(hole: HoleSpec, length_mm: float = DEFAULT_LENGTH_MM) -> PegSpec:
    """The mating peg of a hole: its negative.

    Args:
        hole: The hole.
        length_mm: Shell length above the tip.

    Returns:
        The peg, named after the hole and mating it, seated at the hole floor: outline
        shrunk by the clearance, solids as recesses grown by it, slots as tabs shrunk by it.

    Raises:
        ValueError: If the clearance is too large for a narrow part of the outline.
    """
    c = hole.clearance_mm
    recesses = tuple(
        PegFeature(
            s.name,
            shapes.offset_polygon(s.outline_mm, c),
            hole.depth_mm - s.depth_mm + RECESS_MARGIN_MM,
        )
        for s in hole.solids
    )
    tabs = tuple(
        PegFeature(
            s.name, shapes.offset_polygon(s.outline_mm, -c), max(0.0, hole.depth_mm - s.depth_mm)
        )
        for s in hole.slots
    )
    return PegSpec(
        name=hole.name,
        outline_mm=shapes.offset_polygon(hole.outline_mm, -c),
        recesses=recesses,
        tabs=tabs,
        symmetry=hole.symmetry,
        length_mm=max(length_mm, hole.depth_mm + RECESS_MARGIN_MM + 1.0),
        mates=(hole.name,),
        seated_depth_mm=hole.depth_mm,
        description=f"negative of hole {hole.name!r}",
    )


def seated_depth_in(
    peg: PegSpec, hole: HoleSpec, shift_mm: tuple[float, float] = (0.0, 0.0)
) -> float:
    """How deep the peg's tip goes into a hole with the peg frame on the hole frame.

    Args:
        peg: The peg.
        hole: The hole.
        shift_mm: Offset of the peg frame from the hole frame, hole axes.

    Returns:
        Depth of the tip below the plate top in mm, where the first of its faces lands
        on the hole (or on the plate around it).
    """
    points, profile = peg.contact_samples()
    return float((hole.depth_at(points + np.asarray(shift_mm)) + profile).min())


FREE_SET_RAYS = 72
"""Directions in which :func:`free_set_in` finds the edge of the free set (every 5 degrees)."""
FREE_SET_REACH_MM = 2.0
"""Farthest :func:`free_set_in` looks: a plug in its mate has tenths of a millimetre of play."""
_FREE_SET_HALVINGS = 16
"""Bisection steps per direction: the edge to 2 mm / 2^16, 0.03 um."""


@functools.lru_cache(maxsize=64)
def free_set_in(peg: PegSpec, hole: HoleSpec) -> FloatArray:
    """The free set of a peg in a hole: where its frame may be and the peg still seat.

    The peg frame on the hole frame is the mating pose; a shift is free when the peg's
    contact samples still reach the depth they reach there (:func:`seated_depth_in`): no
    face lands on the plate, a feature or a shallower floor. The edge is found by bisection
    along :data:`FREE_SET_RAYS` directions from the mating pose, out to
    :data:`FREE_SET_REACH_MM`.

    Args:
        peg: The peg.
        hole: A hole it mates.

    Returns:
        ``(FREE_SET_RAYS, 2)`` points on the free set's edge, hole frame, mm,
        counter-clockwise (read-only: computed once per peg and hole).
    """
    points, profile = peg.contact_samples()
    seated = seated_depth_in(peg, hole)
    angles = np.linspace(0.0, 2.0 * math.pi, FREE_SET_RAYS, endpoint=False)
    rays = np.column_stack([np.cos(angles), np.sin(angles)])

    def free(reach: FloatArray) -> NDArray[np.bool_]:
        shifted = points[None, :, :] + (reach[:, None] * rays)[:, None, :]
        depth = hole.depth_at(shifted.reshape(-1, 2)).reshape(len(rays), -1) + profile
        return np.asarray(depth.min(axis=1) >= seated - 1e-6)

    low = np.zeros(len(rays))
    high = np.full(len(rays), FREE_SET_REACH_MM)
    beyond = free(high)
    for _ in range(_FREE_SET_HALVINGS):
        mid = 0.5 * (low + high)
        inside = free(mid)
        low = np.where(inside, mid, low)
        high = np.where(inside, high, mid)
    edge = np.where(beyond, FREE_SET_REACH_MM, low)
    found = edge[:, None] * rays
    found.flags.writeable = False
    return found


class PegHeightField:
    """A peg tip seen like a boss standing up from a dark background plane.

    The tip face is at z = 0 facing +z, recesses, tab faces and the housing are below it,
    and the background plane lies at ``-length_mm``. Coordinates are the peg frame; a
    renderer that shows the peg "from below" mirrors the image itself.

    Args:
        peg: The peg.
    """

    def __init__(self, peg: PegSpec) -> None:
        self.peg = peg
        x0, y0, x1, y1 = shapes.bounds(np.vstack(peg.footprint))
        self._box = (x0, y0, x1, y1)

    def height(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """z of the top surface at each of the ``(N, 2)`` points."""
        profile = self.peg.profile(xy)
        return np.where(np.isfinite(profile), -np.nan_to_num(profile), -self.peg.length_mm)

    def label(self, xy: NDArray[np.float64]) -> NDArray[np.int32]:
        """``LABEL_PEG`` on the peg, ``LABEL_TABLE`` on the background."""
        profile = self.peg.profile(xy)
        return np.where(np.isfinite(profile), LABEL_PEG, LABEL_TABLE).astype(np.int32)

    @property
    def z_range(self) -> tuple[float, float]:
        """From the background plane to the tip face."""
        return -self.peg.length_mm, 0.0

    def detail_regions(self) -> list[DetailRegion]:
        """The peg's bounding box (its edges step down to the background)."""
        x0, y0, x1, y1 = self._box
        return [DetailRegion(x0, y0, x1, y1, -self.peg.length_mm, 0.0, LABEL_PEG)]


def peg_heightfield(peg: PegSpec) -> PegHeightField:
    """The peg tip as a height field (see :class:`PegHeightField`).

    Args:
        peg: The peg.

    Returns:
        The height field.
    """
    return PegHeightField(peg)
