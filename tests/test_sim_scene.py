"""Polygon maths, scene files, the scene height field and pegs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from bt_insert.errors import InputError
from bt_insert.geometry import tool_down_pose
from bt_insert.sim import shapes
from bt_insert.sim.cell import free_set_mm
from bt_insert.sim.contact import ContactModel
from bt_insert.sim.heightfield import LABEL_CLUTTER, LABEL_PEG, LABEL_PLATE, LABEL_TABLE
from bt_insert.sim.peg import (
    RECESS_MARGIN_MM,
    free_set_in,
    peg_for,
    peg_heightfield,
    seated_depth_in,
)
from bt_insert.sim.scene_file import (
    builtin_scene_names,
    clear_scene_cache,
    load_scene,
    scene_from_dict,
)


@pytest.fixture(scope="module")
def nuc():
    return load_scene("nuc-backpanel", seed=7)


def _minimal_scene() -> dict:
    return {
        "name": "test",
        "plate": {"size_mm": [100.0, 60.0], "top_z_mm": 70.0},
        "holes": [
            {
                "name": "slot",
                "at": [-20.0, 0.0],
                "depth_mm": 6.0,
                "outline": {"rect": [10.0, 4.0]},
                "features": [
                    {
                        "name": "rib",
                        "kind": "solid",
                        "depth_mm": 1.0,
                        "outline": {"rect": [6.0, 1.0]},
                    }
                ],
            },
            {"name": "bore", "at": [20.0, 0.0], "depth_mm": 5.0, "outline": {"circle": 5.0}},
        ],
    }


# --- shapes ------------------------------------------------------------------------------


def test_area_orientation_and_centroid() -> None:
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    assert shapes.signed_area(square) == pytest.approx(4.0)
    assert shapes.signed_area(square[::-1]) == pytest.approx(-4.0)
    assert shapes.is_ccw(shapes.ensure_ccw(square[::-1]))
    np.testing.assert_allclose(shapes.centroid(square), [1.0, 1.0])
    assert shapes.area(shapes.circle(2.0)) == pytest.approx(math.pi, rel=2e-3)
    assert shapes.area(shapes.stadium(8.34, 2.56)) == pytest.approx(
        (8.34 - 2.56) * 2.56 + math.pi * 1.28**2, rel=2e-3
    )


def test_points_in_polygon_handles_concave_shapes() -> None:
    ell = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 1.0], [1.0, 1.0], [1.0, 4.0], [0.0, 4.0]])
    points = np.array([[0.5, 0.5], [3.0, 0.5], [0.5, 3.0], [3.0, 3.0], [-1.0, 0.5], [2.0, 2.0]])
    np.testing.assert_array_equal(
        shapes.points_in_polygon(points, ell), [True, True, True, False, False, False]
    )


def test_self_intersection_detected() -> None:
    bowtie = np.array([[0.0, 0.0], [2.0, 2.0], [2.0, 0.0], [0.0, 2.0]])
    assert shapes.is_self_intersecting(bowtie)
    assert not shapes.is_self_intersecting(shapes.star(5, 10.0, 4.0))


def test_offset_moves_every_edge() -> None:
    grown = shapes.offset_polygon(shapes.rect(10.0, 4.0), 0.2)
    assert shapes.area(grown) == pytest.approx(10.4 * 4.4)
    shrunk = shapes.offset_polygon(shapes.rect(10.0, 4.0)[::-1], -0.2)
    assert shapes.area(shrunk) == pytest.approx(9.6 * 3.6)
    with pytest.raises(ValueError, match="folds"):
        shapes.offset_polygon(shapes.rect(10.0, 0.3), -0.2)


def test_containment_of_polygons() -> None:
    outer = shapes.rect(10.0, 4.0)
    assert shapes.polygon_inside(shapes.rect(6.0, 1.0), outer)
    assert not shapes.polygon_inside(shapes.rect(6.0, 1.0) + np.array([4.0, 0.0]), outer)
    assert shapes.polygons_intersect(outer, shapes.rect(2.0, 2.0) + np.array([5.5, 0.0]))
    assert not shapes.polygons_intersect(outer, shapes.rect(2.0, 2.0) + np.array([7.0, 0.0]))


# --- built-in scenes ---------------------------------------------------------------------


def test_builtin_scenes_load_with_their_hole_counts() -> None:
    counts = {"nuc-backpanel": 5, "printed": 9, "puzzle": 15}
    assert set(counts) <= set(builtin_scene_names())
    for name, count in counts.items():
        scene = load_scene(name, seed=3)
        assert len(scene.holes) == count
        assert scene.plate.top_z > 50.0  # above the detection height threshold
        centres = np.array([h.xy for h in scene.holes])
        gaps = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
        assert gaps[~np.eye(count, dtype=bool)].min() > 25.0
        assert all(c.top_z < 50.0 for c in scene.clutter)


def test_symmetry_is_derived_from_the_shape(nuc) -> None:
    period = {h.name: h.spec.symmetry for h in nuc.holes}
    assert period == pytest.approx(
        {
            "hdmi": 2 * math.pi,
            "usb-a": 2 * math.pi,
            "usb-c": math.pi,
            "rj45": 2 * math.pi,
            "dc-jack": 0.0,
        }
    )
    printed = {h.name: h.spec.symmetry for h in load_scene("printed").holes}
    assert printed["square"] == pytest.approx(math.pi / 2)
    assert printed["triangle"] == pytest.approx(2 * math.pi / 3)
    assert printed["star"] == pytest.approx(2 * math.pi / 5)
    assert printed["hexagon"] == pytest.approx(math.pi / 3)
    assert printed["l-shape"] == pytest.approx(2 * math.pi)
    assert printed["circle"] == 0.0
    assert printed["keyed-disc"] == pytest.approx(2 * math.pi)  # one notch: one mating yaw


def test_outlines_are_centred_on_their_centroid(nuc) -> None:
    for hole in nuc.holes:
        np.testing.assert_allclose(shapes.centroid(hole.spec.outline_mm), [0.0, 0.0], atol=1e-9)


def test_placement_is_deterministic_under_a_seed() -> None:
    a = load_scene("nuc-backpanel", seed=11)
    b = load_scene("nuc-backpanel", seed=11)
    c = load_scene("nuc-backpanel", seed=12)
    np.testing.assert_array_equal(a.holes[0].T_world_hole, b.holes[0].T_world_hole)
    assert not np.allclose(a.holes[0].T_world_hole, c.holes[0].T_world_hole)
    nominal = load_scene("nuc-backpanel", seed=11, randomize=False)
    np.testing.assert_allclose(nominal.plate.T_world_plate[:3, 3], [400.0, 0.0, 70.0])
    assert nominal.holes[0].yaw == pytest.approx(0.0)


def test_placements_of_one_file_share_its_holes_and_pegs() -> None:
    clear_scene_cache()
    a = load_scene("nuc-backpanel", seed=21)
    b = load_scene("nuc-backpanel", seed=22)
    assert all(x.spec is y.spec for x, y in zip(a.holes, b.holes, strict=True))
    assert all(x is y for x, y in zip(a.plugs, b.plugs, strict=True))
    assert not np.allclose(a.plate.T_world_plate, b.plate.T_world_plate)
    # Shared is as built afresh: outlines, features, profiles and contact samples.
    shared = [(peg.outline_mm, peg.radius, *peg.contact_samples()) for peg in b.plugs]
    clear_scene_cache()
    fresh = load_scene("nuc-backpanel", seed=22)
    assert fresh.plugs[0] is not b.plugs[0]
    for arrays, peg in zip(shared, fresh.plugs, strict=True):
        again = (peg.outline_mm, peg.radius, *peg.contact_samples())
        for x, y in zip(arrays, again, strict=True):
            np.testing.assert_array_equal(x, y)
    for x, y in zip(b.holes, fresh.holes, strict=True):
        np.testing.assert_array_equal(x.spec.outline_mm, y.spec.outline_mm)
        np.testing.assert_array_equal(x.T_world_hole, y.T_world_hole)
    # Another entry is another hole; a bad one is reported every time it is loaded.
    data = _minimal_scene()
    first = scene_from_dict(data, "ok.yaml").holes[1].spec
    data["holes"][1]["clearance_mm"] = 0.3
    assert scene_from_dict(data, "ok.yaml").holes[1].spec.clearance_mm == 0.3
    assert scene_from_dict(_minimal_scene(), "ok.yaml").holes[1].spec is first
    data["holes"][1]["depth_mm"] = -1.0
    for _ in range(2):
        with pytest.raises(InputError, match="depth_mm"):
            scene_from_dict(data, "bad.yaml")


# --- height field ------------------------------------------------------------------------


def test_height_field_values(nuc) -> None:
    top = nuc.plate.top_z
    usb_a, usb_c, rj45, dc = (nuc.hole(n) for n in ("usb-a", "usb-c", "rj45", "dc-jack"))
    points = np.vstack(
        [
            nuc.plate.T_world_plate[:2, 3] + [0.0, 25.0],  # plate, between the holes
            usb_c.to_world([[0.0, 0.9]])[0],  # USB-C floor beside the tongue
            usb_a.to_world([[0.0, 1.1]])[0],  # USB-A tongue top
            usb_a.to_world([[0.0, -2.0]])[0],  # USB-A floor beside the tongue
            rj45.to_world([[0.0, 4.3]])[0],  # RJ45 latch slot outside the main outline
            dc.xy,  # DC-jack pin top
            dc.to_world([[2.5, 0.0]])[0],  # DC-jack bore floor
            [0.0, -400.0],  # bare table
        ]
    )
    z, label = nuc.height_and_label(points)
    np.testing.assert_allclose(
        z, [top, top - 7.0, top - 1.0, top - 10.0, top - 14.0, top - 1.5, top - 9.0, 0.0]
    )
    assert label[0] == LABEL_PLATE and label[-1] == LABEL_TABLE
    assert list(label[1:7]) == [
        usb_c.label,
        usb_a.label,
        usb_a.label,
        rj45.label,
        dc.label,
        dc.label,
    ]
    np.testing.assert_array_equal(nuc.height(points), z)
    np.testing.assert_array_equal(nuc.label(points), label)
    assert nuc.label(nuc.clutter[0].outline_mm.mean(axis=0, keepdims=True))[0] == LABEL_CLUTTER


def test_height_field_range_and_detail_regions(nuc) -> None:
    low, high = nuc.z_range
    assert low == pytest.approx(0.0) and high == pytest.approx(nuc.plate.top_z)
    regions = nuc.detail_regions()
    assert {r.label for r in regions} >= {h.label for h in nuc.holes}
    rj45 = nuc.hole("rj45")
    box = next(r for r in regions if r.label == rj45.label)
    slot_point = rj45.to_world([[0.0, 4.6]])[0]
    assert box.xmin <= slot_point[0] <= box.xmax and box.ymin <= slot_point[1] <= box.ymax
    assert box.zmin == pytest.approx(nuc.plate.top_z - 14.0)


def test_height_field_is_vectorised_over_many_points(nuc) -> None:
    rng = np.random.default_rng(0)
    points = nuc.plate.T_world_plate[:2, 3] + rng.uniform(-100, 100, (200_000, 2))
    z = nuc.height(points)
    assert z.shape == (200_000,)
    depths = (0.0, 1.0, 1.2, 1.5, 7.0, 8.0, 9.0, 10.0, 14.0)
    levels = {0.0, *(c.top_z for c in nuc.clutter), *(nuc.plate.top_z - d for d in depths)}
    assert set(np.unique(z)) <= levels
    assert np.count_nonzero(z < nuc.plate.top_z - 0.5) > 0


# --- bad scene files ---------------------------------------------------------------------


def _write(tmp_path: Path, data: dict) -> str:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return str(path)


def test_minimal_scene_file_loads(tmp_path: Path) -> None:
    scene = load_scene(_write(tmp_path, _minimal_scene()), seed=0)
    assert [h.name for h in scene.holes] == ["slot", "bore"]
    assert scene.holes[0].spec.symmetry == pytest.approx(math.pi)


def test_unknown_key_names_file_and_key_path(tmp_path: Path) -> None:
    data = _minimal_scene()
    data["holes"][1]["colour"] = "red"
    path = _write(tmp_path, data)
    with pytest.raises(InputError, match=r"bad\.yaml: holes\.1\.colour: Extra inputs"):
        load_scene(path)


def test_self_intersecting_outline_is_rejected(tmp_path: Path) -> None:
    data = _minimal_scene()
    data["holes"][1]["outline"] = {"polygon": [[0, 0], [4, 4], [4, 0], [0, 4]]}
    with pytest.raises(
        InputError, match=r"bad\.yaml: holes\.1\.outline: polygon is self-intersecting"
    ):
        load_scene(_write(tmp_path, data))


def test_solid_feature_outside_its_hole_is_rejected(tmp_path: Path) -> None:
    data = _minimal_scene()
    data["holes"][0]["features"][0]["outline"] = {"rect": [6.0, 1.0], "at": [4.0, 0.0]}
    with pytest.raises(
        InputError, match=r"holes\.0\.features\.0\.outline: solid feature 'rib' is not inside"
    ):
        load_scene(_write(tmp_path, data))


def test_non_positive_depth_and_overlap_are_rejected(tmp_path: Path) -> None:
    data = _minimal_scene()
    data["holes"][1]["depth_mm"] = 0.0
    with pytest.raises(InputError, match=r"holes\.1\.depth_mm: Input should be greater than 0"):
        scene_from_dict(data, "bad.yaml")
    data = _minimal_scene()
    data["holes"][1]["at"] = [-16.0, 1.0]
    with pytest.raises(InputError, match=r"holes\.1: hole 'bore' overlaps holes\.0"):
        scene_from_dict(data, "bad.yaml")
    data = _minimal_scene()
    data["holes"][0]["features"][0]["depth_mm"] = 6.0
    with pytest.raises(InputError, match=r"features\.0\.depth_mm: solid 'rib' top"):
        scene_from_dict(data, "bad.yaml")


def test_unknown_scene_name_lists_the_builtins() -> None:
    with pytest.raises(InputError, match="nuc-backpanel"):
        load_scene("no-such-scene")


# --- pegs --------------------------------------------------------------------------------


def test_peg_is_the_hole_shrunk_by_the_clearance(nuc) -> None:
    hole = nuc.hole("usb-a").spec
    peg = peg_for(hole)
    assert shapes.area(peg.outline_mm) == pytest.approx(12.1 * 5.3)
    (recess,) = peg.recesses
    assert shapes.area(recess.outline_mm) == pytest.approx(11.4 * 2.4)
    assert recess.height_mm == pytest.approx(9.0 + RECESS_MARGIN_MM)
    assert peg.symmetry == hole.symmetry
    rj45 = peg_for(nuc.hole("rj45").spec)
    (tab,) = rj45.tabs
    assert shapes.area(tab.outline_mm) == pytest.approx(3.6 * 1.1)
    assert tab.height_mm == 0.0


def test_the_free_set_of_a_negative_is_its_clearance_on_every_side() -> None:
    printed = load_scene("printed", seed=0)
    square = free_set_in(printed.peg("square"), printed.hole("square").spec)
    assert square.min(axis=0) == pytest.approx([-0.3, -0.3], abs=3e-3)
    assert square.max(axis=0) == pytest.approx([0.3, 0.3], abs=3e-3)
    # Its corners: the square plug moves diagonally into the corners of its mate (the
    # samples stand 1 um inside the outline, so the set is 1 um wider a side).
    assert np.abs(square).sum(axis=1).max() == pytest.approx(0.6, abs=3e-3)
    circle = free_set_in(printed.peg("circle"), printed.hole("circle").spec)
    assert np.hypot(*circle.T) == pytest.approx(np.full(len(circle), 0.3), abs=2e-3)
    # The round plug in the square opening: the square's free set, corners and all.
    in_square = free_set_in(printed.peg("circle"), printed.hole("square").spec)
    assert np.abs(in_square).sum(axis=1).max() == pytest.approx(0.6, abs=3e-3)
    assert not in_square.flags.writeable  # computed once and shared


def test_the_free_set_of_a_plug_is_bounded_by_its_features_too(nuc) -> None:
    # The USB-A shell has 0.25 mm a side in its receptacle across, 0.9 mm below and 0.3
    # above; the tongue in the plug's cavity leaves 0.2 mm a side and 0.15 mm above and below.
    usb_a = free_set_in(nuc.peg("usb-a"), nuc.hole("usb-a").spec)
    assert usb_a.min(axis=0) == pytest.approx([-0.2, -0.15], abs=2e-3)
    assert usb_a.max(axis=0) == pytest.approx([0.2, 0.15], abs=2e-3)
    assert free_set_mm(nuc, nuc.peg("usb-a")) == pytest.approx(usb_a)


def test_peg_heightfield_shows_the_tip_face_and_recesses(nuc) -> None:
    peg = peg_for(nuc.hole("dc-jack").spec)
    field = peg_heightfield(peg)
    points = np.array([[2.5, 0.0], [0.0, 0.0], [5.0, 0.0]])
    np.testing.assert_allclose(
        field.height(points), [0.0, -peg.recesses[0].height_mm, -peg.length_mm]
    )
    np.testing.assert_array_equal(field.label(points), [LABEL_PEG, LABEL_PEG, LABEL_TABLE])
    assert field.z_range == (-peg.length_mm, 0.0)
    (region,) = field.detail_regions()
    assert region.label == LABEL_PEG and region.xmax == pytest.approx(2.95, abs=1e-3)


# --- plugs apart from holes --------------------------------------------------------------


def test_holes_without_plugs_get_their_negatives(nuc) -> None:
    for name in ("printed", "puzzle"):
        scene = load_scene(name)
        assert not scene.plugs
        for hole, peg in zip(scene.holes, scene.pegs, strict=True):
            assert peg.name == hole.name and peg.mates == (hole.name,)
            assert peg.seated_depth_mm == hole.spec.depth_mm
            assert hole.spec.seating_force_n == 0.0
    # A scene file's own plugs replace the negatives of the holes they mate.
    assert [p.description.startswith("negative") for p in nuc.pegs] == [False] * 5


def test_the_built_in_plugs_are_modelled_on_the_real_ones(nuc) -> None:
    usb_a = nuc.peg("usb-a")
    # Shell face, contact plate 0.3 mm back, the cavity the tongue goes into, the housing.
    points = np.array([[5.85, 0.3], [0.0, -0.85], [0.0, 1.1], [7.5, 0.3], [9.0, 0.0]])
    profile = usb_a.profile(points)
    np.testing.assert_allclose(profile[:4], [0.0, 0.3, 9.5, 10.0])
    assert np.isnan(profile[4])
    assert usb_a.symmetry == pytest.approx(2 * math.pi)  # keyed by its contact plate
    assert nuc.peg("usb-c").symmetry == pytest.approx(math.pi)
    assert nuc.peg("dc-jack").symmetry == 0.0
    (latch,) = nuc.peg("rj45").tabs
    assert latch.height_mm == pytest.approx(2.0)
    for peg in nuc.pegs:
        assert seated_depth_in(peg, nuc.hole(peg.name).spec) == pytest.approx(
            peg.seated_depth_mm, abs=1e-6
        )


def _mains_scene() -> dict:
    """A NEMA 5-15 socket: one hole, three openings; its plug stands on two blades and a pin."""
    return {
        "name": "mains",
        "plate": {"size_mm": [80.0, 60.0], "top_z_mm": 70.0},
        "holes": [
            {
                "name": "nema-5-15",
                "at": [0.0, 0.0],
                "depth_mm": 18.0,
                "seating_force_n": 15.0,
                "seating_travel_mm": 3.0,
                "outline": {"rect": [2.0, 7.9], "at": [-6.35, 0.0]},
                "features": [
                    {
                        "name": "neutral",
                        "kind": "opening",
                        "depth_mm": 18.0,
                        "outline": {"rect": [2.0, 9.5], "at": [6.35, 0.0]},
                    },
                    {
                        "name": "ground",
                        "kind": "opening",
                        "depth_mm": 20.0,
                        "outline": {"circle": 5.3, "at": [0.0, -11.0]},
                    },
                ],
            }
        ],
        "pegs": [
            {
                "name": "nema-plug",
                "mates": ["nema-5-15"],
                "outline": {"rect": [30.0, 36.0], "at": [0.0, -4.0]},
                "mating_length_mm": 18.7,
                "length_mm": 40.0,
                "features": [
                    {
                        "name": "hot",
                        "kind": "protrusion",
                        "length_mm": 15.9,
                        "outline": {"rect": [1.5, 6.3], "at": [-6.35, 0.0]},
                    },
                    {
                        "name": "neutral",
                        "kind": "protrusion",
                        "length_mm": 15.9,
                        "outline": {"rect": [1.5, 7.9], "at": [6.35, 0.0]},
                    },
                    {
                        "name": "ground",
                        "kind": "protrusion",
                        "length_mm": 18.7,
                        "outline": {"circle": 4.8, "at": [0.0, -11.0]},
                    },
                ],
            }
        ],
    }


def test_a_mains_socket_is_one_hole_with_three_openings_and_one_plug() -> None:
    scene = scene_from_dict(_mains_scene(), "mains.yaml")
    (hole,) = scene.holes
    assert len(hole.spec.cavities) == 3
    plug = scene.peg("nema-5-15")  # the plug that mates the socket, found by the hole's name
    assert plug.name == "nema-plug" and plug.face_mm == pytest.approx(18.7)
    # The ground pin is longest: its end is the tip; the blades end 2.8 mm behind it.
    assert sorted(p.height_mm for p in plug.protrusions) == pytest.approx([0.0, 2.8, 2.8])
    model = ContactModel(scene, plug)
    x, y = hole.xy
    top = scene.plate.top_z
    for z in np.arange(top + 0.5, top - 20.5, -0.02):
        state = model.update(tool_down_pose(float(x), float(y), z, hole.yaw))
    # 15 N of blade contacts to pass: pressed far enough the face comes down on the plate.
    assert state.seated and state.depth_mm == pytest.approx(18.7, abs=0.01)
    data = _mains_scene()
    data["holes"][0]["features"][0]["outline"] = {"rect": [2.0, 9.5], "at": [-5.5, 0.0]}
    with pytest.raises(InputError, match=r"features\.0\.outline: opening 'neutral' overlaps"):
        scene_from_dict(data, "mains.yaml")


def test_a_decoy_mates_no_hole() -> None:
    scene = load_scene(str(Path(__file__).parent / "data" / "decoy.yaml"))
    decoy = scene.peg("mini-hdmi")
    assert decoy.is_decoy and scene.mating_holes(decoy) == ()
    assert decoy.seated_depth_mm == 7.0
    # A decoy's frame is its own body's centroid.
    assert np.allclose(shapes.centroid(decoy.outline_mm), 0.0, atol=1e-9)


def test_identical_holes_mate_the_same_peg() -> None:
    twins = load_scene(str(Path(__file__).parent / "data" / "twin-usb.yaml"))
    peg = twins.peg("usb-a-left")
    assert [h.name for h in twins.mating_holes(peg)] == ["usb-a-left", "usb-a-right"]
    assert twins.peg("hdmi").mates == ("hdmi",)
    data = yaml.safe_load((Path(__file__).parent / "data" / "twin-usb.yaml").read_text())
    data["pegs"] = [
        {
            "name": "usb-plug",
            "mates": ["usb-a-left", "usb-a-right"],
            "outline": {"rect": [12.0, 5.2]},
            "mating_length_mm": 10.0,
            "features": [
                {
                    "name": "cavity",
                    "kind": "recess",
                    "depth_mm": 9.5,
                    "outline": {"rect": [11.4, 2.4], "at": [0.0, 1.1]},
                },
            ],
        }
    ]
    scene = scene_from_dict(data, "twins.yaml")
    assert scene.peg("usb-a-right").name == "usb-plug"
    assert [p.name for p in scene.pegs] == ["usb-plug", "hdmi"]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"mates": ["nope"]}, r"pegs\.0\.mates\.0: no hole 'nope'"),
        ({"mating_length_mm": 12.0}, r"pegs\.0\.mating_length_mm: plug 'slot-plug' seats 6\.00"),
        ({"outline": {"rect": [10.0, 4.0]}}, r"seats .* has no play|moved by"),
        (
            {
                "features": [
                    {
                        "name": "x",
                        "kind": "recess",
                        "length_mm": 2.0,
                        "outline": {"rect": [1.0, 1.0]},
                    }
                ]
            },
            r"pegs\.0\.features\.0: Value error, a recess takes depth_mm",
        ),
        ({"name": "bore"}, r"pegs\.0\.name: peg 'bore' is named after a hole it does not mate"),
    ],
)
def test_bad_plugs_are_rejected_with_their_key_path(change: dict, message: str) -> None:
    data = _minimal_scene()
    plug = {
        "name": "slot-plug",
        "mates": ["slot"],
        "outline": {"rect": [9.6, 3.6]},
        "mating_length_mm": 6.0,
        "features": [
            {"name": "rib", "kind": "recess", "depth_mm": 5.5, "outline": {"rect": [6.4, 1.4]}}
        ],
    }
    plug.update(change)
    data["pegs"] = [plug]
    with pytest.raises(InputError, match=message):
        scene_from_dict(data, "bad.yaml")


def test_seating_defaults_and_bounds() -> None:
    scene = scene_from_dict(_minimal_scene(), "ok.yaml")
    assert scene.hole("slot").spec.seating_force_n == 0.0
    assert scene.hole("bore").spec.seating_travel_mm == pytest.approx(1.5)
    data = _minimal_scene()
    data["holes"][1]["seating_travel_mm"] = 9.0
    with pytest.raises(InputError, match=r"holes\.1\.seating_travel_mm: 9\.0 mm is deeper"):
        scene_from_dict(data, "bad.yaml")
