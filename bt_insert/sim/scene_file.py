"""Scene files: the YAML schema of a scene and the builder that turns one into a Scene.

Scene file keys (unknown keys are errors; lengths in mm, angles in degrees)::

    name, description, table_z_mm
    plate: {size_mm: [w, h], top_z_mm, placement: {xy_mm, yaw_deg,
            randomize: {x_mm: [lo, hi], y_mm: [lo, hi], yaw_deg: [lo, hi]}}}
    defaults: {clearance_mm, chamfer_mm, seating_force_n, seating_travel_mm}
    holes: - {name, at: [x, y] (plate frame), yaw_deg, depth_mm, outline: SHAPE,
              clearance_mm, chamfer_mm, seating_force_n, seating_travel_mm,
              features: - {name, kind: solid | slot | opening, depth_mm, outline: SHAPE}}
    pegs: - {name, description, mates: [hole names], outline: SHAPE, mating_length_mm,
             length_mm, housing: {outline: SHAPE, setback_mm},
             features: - {name, kind: recess, outline: SHAPE, depth_mm}
                       - {name, kind: tab, outline: SHAPE, setback_mm}
                       - {name, kind: protrusion, outline: SHAPE, length_mm}}
    clutter: - {name, outline: SHAPE, at: [x, y] (world), yaw_deg, height_mm}

    SHAPE = one of {rect: [w, h]}, {stadium: [w, h]}, {circle: diameter},
            {polygon: [[x, y], ...]}, {regular: {sides, circumradius, phase_deg}},
            {star: {points, outer, inner, phase_deg}}, plus optional rotate_deg and at.

Hole outlines are re-centred on the outline's area centroid (features move with it).

A peg (a plug) is defined apart from the holes, in the coordinates of the first hole it
mates (its outline as given there, moved with that hole's re-centring); a decoy, which
mates nothing, is centred on its body. ``outline`` is the body: the mating part's
cross-section (a shell). A recess is cut ``depth_mm`` up into the body from its face; a
protrusion (pin, blade, tongue) stands ``length_mm`` out in front of it, and the body face
lies behind the longest one; a tab lies outside the body, its face ``setback_mm`` behind
the tip. The housing (overmould) surrounds the mating part with its face
``setback_mm`` behind the tip (the mating length by default). ``mating_length_mm`` is how
deep the plug's tip goes when seated; the loader checks that it seats that deep in every
hole it mates. Every hole no peg mates gets its negative, named after it. The hole's
``seating_force_n`` is what it takes to push a mating peg through the last
``seating_travel_mm`` (spring contacts, detents).
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, cast

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from bt_insert import geometry
from bt_insert.config import format_validation_error
from bt_insert.errors import InputError
from bt_insert.geometry import FloatArray
from bt_insert.inputs import MAX_SCENE_BYTES, load_yaml
from bt_insert.sim import shapes
from bt_insert.sim.peg import PegFeature, PegSpec, peg_for, seated_depth_in
from bt_insert.sim.scene import (
    ClutterItem,
    FeatureSpec,
    HoleSpec,
    PlacedHole,
    Plate,
    Scene,
    profile_period,
)

SCENES_DIR = Path(__file__).parent / "scenes"
_SCENES: OrderedDict[tuple[str, bytes, int, bool], Scene] = OrderedDict()
"""Scenes loaded before, by file, content digest, seed and randomisation."""
_SCENES_KEPT = 16
_SCENES_LOCK = threading.Lock()
_Built = TypeVar("_Built")
_SHAPES: OrderedDict[str, Any] = OrderedDict()
"""Holes and pegs built before, by their validated file entries: a placement does not
change them, so every seed of one file shares them (and what they cache)."""
HOLE_EDGE_MARGIN_MM = 2.0
"""Least plate material between a hole and the plate edge."""
SEATED_DEPTH_TOLERANCE_MM = 0.05
"""A plug must seat within this of its ``mating_length_mm`` in every hole it mates."""
PLAY_PROBE_MM = 0.03
"""A plug must still seat when moved this far along either axis: it needs some play."""
MAX_POLYGON_VERTICES = 1024
"""Most vertices of one outline: the simple-polygon check is quadratic in them."""
MAX_HOLE_EXTENT_MM = 100.0
"""Largest side of a hole's bounding box: connector openings are a few tens of mm."""

Length = Annotated[float, Field(gt=0, le=1000)]
"""A size in mm: positive and at most a metre."""
Depth = Annotated[float, Field(gt=0, le=200)]
Position = Annotated[float, Field(ge=-1000, le=1000)]
"""A coordinate in mm in the plate or world frame."""
Angle = Annotated[float, Field(ge=-360, le=360)]


class _Strict(BaseModel):
    # NaN and infinity are rejected: a NaN coordinate would pass every range check.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class _RegularFile(_Strict):
    sides: int = Field(ge=3, le=MAX_POLYGON_VERTICES)
    circumradius: Length
    phase_deg: Angle = 0.0


class _StarFile(_Strict):
    points: int = Field(ge=3, le=MAX_POLYGON_VERTICES // 2)
    outer: Length
    inner: Length
    phase_deg: Angle = 90.0


class _ShapeFile(_Strict):
    """Exactly one of the shape keys, then an optional rotation and offset."""

    rect: tuple[Length, Length] | None = None
    stadium: tuple[Length, Length] | None = None
    circle: Length | None = Field(None, description="diameter")
    polygon: list[tuple[Position, Position]] | None = Field(None, max_length=MAX_POLYGON_VERTICES)
    regular: _RegularFile | None = None
    star: _StarFile | None = None
    rotate_deg: Angle = 0.0
    at: tuple[Position, Position] = (0.0, 0.0)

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
    kind: Literal["solid", "slot", "opening"]
    depth_mm: Depth
    outline: _ShapeFile


class _HoleFile(_Strict):
    name: str
    at: tuple[Position, Position] = Field(description="opening centroid in the plate frame")
    yaw_deg: Angle = 0.0
    depth_mm: Depth
    outline: _ShapeFile
    features: list[_FeatureFile] = Field(default=[], max_length=16)
    clearance_mm: float | None = Field(None, ge=0.1, le=0.3)
    chamfer_mm: float | None = Field(None, ge=0.0, le=2.0)
    seating_force_n: float | None = Field(None, ge=0.0, le=200.0)
    seating_travel_mm: Depth | None = None


class _PegFeatureFile(_Strict):
    name: str
    kind: Literal["recess", "tab", "protrusion"]
    outline: _ShapeFile
    depth_mm: Depth | None = Field(None, description="recess: cut up into the body")
    setback_mm: float | None = Field(None, ge=0.0, le=200.0, description="tab: face behind the tip")
    length_mm: Depth | None = Field(None, description="protrusion: out of the face")

    @model_validator(mode="after")
    def _size_of_kind(self) -> _PegFeatureFile:
        needed = {"recess": "depth_mm", "tab": "setback_mm", "protrusion": "length_mm"}[self.kind]
        given = [k for k in ("depth_mm", "setback_mm", "length_mm") if getattr(self, k) is not None]
        if given != [needed]:
            raise ValueError(f"a {self.kind} takes {needed} (and only it), got {given or 'none'}")
        return self


class _HousingFile(_Strict):
    outline: _ShapeFile
    setback_mm: Depth | None = Field(None, description="face behind the tip")


class _PegFile(_Strict):
    name: str
    description: str = ""
    mates: list[str] = Field(
        max_length=64, description="holes the plug seats in; empty for a decoy"
    )
    outline: _ShapeFile
    mating_length_mm: Depth
    length_mm: Depth = 25.0
    housing: _HousingFile | None = None
    features: list[_PegFeatureFile] = Field(default=[], max_length=16)


class _RandomizeFile(_Strict):
    x_mm: tuple[Position, Position] = (0.0, 0.0)
    y_mm: tuple[Position, Position] = (0.0, 0.0)
    yaw_deg: tuple[Angle, Angle] = (0.0, 0.0)

    @model_validator(mode="after")
    def _ordered(self) -> _RandomizeFile:
        for key in ("x_mm", "y_mm", "yaw_deg"):
            lo, hi = getattr(self, key)
            if lo > hi:
                raise ValueError(f"{key}: range [{lo}, {hi}] is reversed")
        return self


class _PlacementFile(_Strict):
    xy_mm: tuple[Position, Position] = (400.0, 0.0)
    yaw_deg: Angle = 0.0
    randomize: _RandomizeFile = Field(default_factory=_RandomizeFile)


class _PlateFile(_Strict):
    size_mm: tuple[Length, Length]
    top_z_mm: Length
    placement: _PlacementFile = Field(default_factory=_PlacementFile)


class _DefaultsFile(_Strict):
    clearance_mm: float = Field(default=0.2, ge=0.1, le=0.3)
    chamfer_mm: float = Field(default=0.35, ge=0.0, le=2.0)
    seating_force_n: float = Field(default=0.0, ge=0.0, le=200.0)
    seating_travel_mm: Depth = 1.5


class _ClutterFile(_Strict):
    name: str
    outline: _ShapeFile
    at: tuple[Position, Position] = (0.0, 0.0)
    yaw_deg: Angle = 0.0
    height_mm: Length


class _SceneFile(_Strict):
    name: str
    description: str = ""
    table_z_mm: Position = 0.0
    plate: _PlateFile
    defaults: _DefaultsFile = Field(default_factory=_DefaultsFile)
    holes: list[_HoleFile] = Field(min_length=1, max_length=64)
    pegs: list[_PegFile] = Field(default=[], max_length=64)
    clutter: list[_ClutterFile] = Field(default=[], max_length=64)


def builtin_scene_names() -> list[str]:
    """Names of the scenes shipped with the package.

    Returns:
        Sorted scene names (file stems in ``bt_insert/sim/scenes``).
    """
    return sorted(p.stem for p in SCENES_DIR.glob("*.yaml"))


def clear_scene_cache() -> None:
    """Forgets the scenes :func:`load_scene` keeps (the next load builds them again)."""
    with _SCENES_LOCK:
        _SCENES.clear()
        _SHAPES.clear()


def load_scene(name_or_path: str | Path, seed: int = 0, randomize: bool = True) -> Scene:
    """Loads a built-in scene by name or a scene YAML file.

    The scene is built once per file content, seed and ``randomize`` in a process and
    shared after: every episode of one placement gets the same object, so the renderer's
    caches of it carry over. Scenes are immutable (frozen dataclasses): never change the
    arrays inside one.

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
    if not path.exists():
        raise InputError(
            f"unknown scene {text_name!r}: neither a built-in "
            f"({', '.join(builtin_scene_names())}) nor a file"
        )
    # Keyed by the file's bytes: an edited scene file is built again. A file over the size
    # limit is left to load_yaml, which names the limit.
    if path.is_file() and path.stat().st_size <= MAX_SCENE_BYTES:
        digest = hashlib.blake2b(path.read_bytes()).digest()
        key = (str(path.resolve()), digest, seed, randomize)
        with _SCENES_LOCK:
            known = _SCENES.get(key)
            if known is not None:
                _SCENES.move_to_end(key)
                return known
    data = load_yaml(path, max_bytes=MAX_SCENE_BYTES)
    scene = scene_from_dict(data, source=str(path), seed=seed, randomize=randomize)
    if path.is_file() and path.stat().st_size <= MAX_SCENE_BYTES:
        with _SCENES_LOCK:
            _SCENES[key] = scene
            while len(_SCENES) > _SCENES_KEPT:
                _SCENES.popitem(last=False)
    return scene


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
    if not 0 <= seed < 2**63:
        raise InputError(f"{source}: seed must be a non-negative integer below 2**63, got {seed}")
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
    if len(poly) > MAX_POLYGON_VERTICES:
        raise InputError(f"{where}: {len(poly)} vertices, at most {MAX_POLYGON_VERTICES}")
    if shapes.is_self_intersecting(poly):
        raise InputError(f"{where}: polygon is self-intersecting")
    if shapes.area(poly) < 1e-6:
        raise InputError(f"{where}: polygon has zero area")
    return shapes.ensure_ccw(poly)


def _shaped(key: str, build: Callable[[], _Built]) -> _Built:
    """What ``build()`` returns, built once per ``key`` (a validated entry as JSON).

    Checks that fail raise before anything is kept, so a bad entry is reported each time.
    """
    with _SCENES_LOCK:
        known = _SHAPES.get(key)
        if known is not None:
            _SHAPES.move_to_end(key)
            return cast(_Built, known)
    built = build()
    with _SCENES_LOCK:
        _SHAPES[key] = built
        while len(_SHAPES) > 8 * _SCENES_KEPT:
            _SHAPES.popitem(last=False)
    return built


def _build_hole(
    spec: _HoleFile, defaults: _DefaultsFile, where: str
) -> tuple[HoleSpec, FloatArray]:
    """The hole's shape and the offset its file outline was re-centred by."""
    outline = _polygon(spec.outline, f"{where}.outline")
    extent = float(np.max(np.ptp(outline, axis=0)))
    if extent > MAX_HOLE_EXTENT_MM:
        raise InputError(
            f"{where}.outline: {extent:.1f} mm across, a hole is at most {MAX_HOLE_EXTENT_MM} mm"
        )
    offset = shapes.centroid(outline)
    features = []
    for j, f in enumerate(spec.features):
        fwhere = f"{where}.features.{j}"
        poly = _polygon(f.outline, f"{fwhere}.outline")
        if f.kind == "opening":
            if shapes.polygons_intersect(poly, outline):
                raise InputError(
                    f"{fwhere}.outline: opening {f.name!r} overlaps its hole outline "
                    "(a cavity that touches it is a slot)"
                )
        elif f.kind == "solid":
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
    travel = (
        spec.seating_travel_mm
        if spec.seating_travel_mm is not None
        else min(defaults.seating_travel_mm, 0.5 * spec.depth_mm)
    )
    if travel > spec.depth_mm:
        raise InputError(
            f"{where}.seating_travel_mm: {travel} mm is deeper than the hole ({spec.depth_mm} mm)"
        )
    hole = HoleSpec(
        name=spec.name,
        outline_mm=outline - offset,
        depth_mm=float(spec.depth_mm),
        features=tuple(features),
        clearance_mm=spec.clearance_mm if spec.clearance_mm is not None else defaults.clearance_mm,
        chamfer_mm=spec.chamfer_mm if spec.chamfer_mm is not None else defaults.chamfer_mm,
        seating_force_n=float(
            spec.seating_force_n if spec.seating_force_n is not None else defaults.seating_force_n
        ),
        seating_travel_mm=float(travel),
    )
    try:
        peg_for(hole)
    except ValueError as error:
        raise InputError(f"{where}.clearance_mm: no mating peg: {error}") from None
    return hole, offset


def _build_peg(
    spec: _PegFile, holes: dict[str, tuple[HoleSpec, FloatArray]], where: str
) -> PegSpec:
    """Builds a plug in the frame of its first mate and checks that it seats in every mate.

    ``holes`` maps a hole name to its shape and the re-centring offset of its file outline.
    """
    for j, name in enumerate(spec.mates):
        if name not in holes:
            raise InputError(f"{where}.mates.{j}: no hole {name!r} (holes: {', '.join(holes)})")
    body = _polygon(spec.outline, f"{where}.outline")
    offset = holes[spec.mates[0]][1] if spec.mates else shapes.centroid(body)
    longest = max([f.length_mm for f in spec.features if f.length_mm is not None], default=0.0)
    recesses, tabs, protrusions = [], [], []
    for j, f in enumerate(spec.features):
        poly = _polygon(f.outline, f"{where}.features.{j}.outline") - offset
        if f.depth_mm is not None:
            recesses.append(PegFeature(f.name, poly, longest + f.depth_mm))
        elif f.setback_mm is not None:
            tabs.append(PegFeature(f.name, poly, float(f.setback_mm)))
        elif f.length_mm is not None:
            protrusions.append(PegFeature(f.name, poly, longest - f.length_mm))
    housing = None
    if spec.housing is not None:
        setback = spec.housing.setback_mm or spec.mating_length_mm
        outline = _polygon(spec.housing.outline, f"{where}.housing.outline") - offset
        housing = PegFeature("housing", outline, float(setback))
    try:
        peg = PegSpec(
            name=spec.name,
            outline_mm=body - offset,
            recesses=tuple(recesses),
            tabs=tuple(tabs),
            protrusions=tuple(protrusions),
            housing=housing,
            face_mm=float(longest),
            length_mm=float(spec.length_mm),
            mates=tuple(spec.mates),
            seated_depth_mm=float(spec.mating_length_mm),
            description=spec.description,
        )
    except ValueError as error:
        raise InputError(f"{where}.length_mm: {error}") from None
    peg = replace(peg, symmetry=profile_period(peg.profile, peg.radius))
    p = PLAY_PROBE_MM
    shifts = ((0.0, 0.0), (p, 0.0), (-p, 0.0), (0.0, p), (0.0, -p))
    for name in spec.mates:
        for shift in shifts:
            depth = seated_depth_in(peg, holes[name][0], shift)
            if abs(depth - spec.mating_length_mm) > SEATED_DEPTH_TOLERANCE_MM:
                moved = f" moved by ({shift[0]:+.2f}, {shift[1]:+.2f}) mm" if any(shift) else ""
                raise InputError(
                    f"{where}.mating_length_mm: plug {spec.name!r}{moved} seats {depth:.2f} mm "
                    f"deep in hole {name!r}, not {spec.mating_length_mm} mm (it collides with "
                    "the hole, has no play, or the length is wrong)"
                )
    return peg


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
    shapes_by_name: dict[str, tuple[HoleSpec, FloatArray]] = {}
    shape_keys: dict[str, str] = {}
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
        hole_key = f"hole {h.model_dump_json()} {spec.defaults.model_dump_json()}"
        hole, offset = _shaped(hole_key, partial(_build_hole, h, spec.defaults, where))
        shape_keys[h.name] = hole_key
        shapes_by_name[h.name] = (hole, offset)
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

    plugs: list[PegSpec] = []
    for i, p in enumerate(spec.pegs):
        where = f"{source}: pegs.{i}"
        if p.name in (q.name for q in plugs):
            raise InputError(f"{where}.name: duplicate peg name {p.name!r}")
        if p.name in names and p.name not in p.mates:
            raise InputError(f"{where}.name: peg {p.name!r} is named after a hole it does not mate")
        # Keyed by the holes it mates as well: it is built and checked in their frames.
        mates = " ".join(shape_keys.get(name, "?") for name in p.mates)
        plugs.append(
            _shaped(
                f"peg {p.model_dump_json()} {mates}", partial(_build_peg, p, shapes_by_name, where)
            )
        )

    clutter = []
    for i, c in enumerate(spec.clutter):
        where = f"{source}: clutter.{i}"
        if spec.table_z_mm + c.height_mm >= plate.top_z:
            raise InputError(f"{where}.height_mm: clutter must stay below the plate top")
        poly = _polygon(c.outline, f"{where}.outline")
        world = shapes.rotate(poly, math.radians(c.yaw_deg)) + np.asarray(c.at)
        clutter.append(ClutterItem(c.name, world, spec.table_z_mm + float(c.height_mm)))
    return Scene(
        spec.name,
        float(spec.table_z_mm),
        plate,
        tuple(placed),
        tuple(clutter),
        seed,
        plugs=tuple(plugs),
    )
