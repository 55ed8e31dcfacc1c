"""Contact model: friction, force-limited entry through the chamfer, walls, jamming, tilt
wedging, seating force, keyed holes, real plugs and the wrench."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_insert.geometry import tool_down_pose
from bt_insert.sim.contact import ContactModel, ContactState
from bt_insert.sim.peg import PegSpec, peg_for
from bt_insert.sim.scene import PlacedHole, Scene
from bt_insert.sim.scene_file import load_scene

STIFFNESS = 40.0
FRICTION = 0.3
NEGATIVES = ["hdmi", "usb-a", "usb-c", "rj45", "dc-jack"]


@pytest.fixture(scope="module")
def nuc() -> Scene:
    return load_scene("nuc-backpanel", seed=5)


@pytest.fixture(scope="module")
def negatives(nuc: Scene) -> dict[str, ContactModel]:
    """Each hole's negative peg, as the scene files without plugs get them."""
    return {
        h.name: ContactModel(nuc, peg_for(h.spec), stiffness_n_per_mm=STIFFNESS) for h in nuc.holes
    }


def _press(
    model: ContactModel,
    hole: PlacedHole,
    offset: tuple[float, float] = (0.0, 0.0),
    dyaw: float = 0.0,
    force: float = 20.0,
    step: float = 0.005,
) -> ContactState:
    """Lowers the tool over a hole (offset in its frame) until it presses with ``force``."""
    model.reset()
    x, y = hole.to_world([offset])[0]
    top = model.scene.plate.top_z
    state = None
    for z in np.arange(top + 0.5, top - 20.0, -step):
        state = model.update(tool_down_pose(x, y, z, hole.yaw + dyaw))
        if -state.wrench[2] >= force:
            break
    assert state is not None
    return state


@pytest.mark.parametrize("name", NEGATIVES)
def test_aligned_negative_peg_drops_in_and_seats(
    nuc: Scene, negatives: dict[str, ContactModel], name: str
) -> None:
    hole = nuc.hole(name)
    state = _press(negatives[name], hole)
    assert state.hole_index == hole.index and state.seated
    assert state.inserted_hole == hole.index
    assert state.depth_mm == pytest.approx(hole.spec.depth_mm)
    # The force rises again at the floor: the tool presses there, not on the plate.
    assert state.wrench[2] == pytest.approx(-20.0, abs=1.0)


@pytest.mark.parametrize("name", NEGATIVES)
def test_aligned_plug_drops_in_and_stops_at_its_mating_length(nuc: Scene, name: str) -> None:
    plug = nuc.peg(name)
    assert plug.description and plug.mates == (name,)
    model = ContactModel(nuc, plug, stiffness_n_per_mm=STIFFNESS)
    state = _press(model, nuc.hole(name), force=15.0)
    assert state.seated, state
    assert state.depth_mm == pytest.approx(plug.seated_depth_mm, abs=0.01)


def test_the_chamfer_pushes_a_peg_in_only_as_hard_as_the_press_allows(
    nuc: Scene, negatives: dict[str, ContactModel]
) -> None:
    hole = nuc.hole("hdmi")
    spec = hole.spec
    # 0.2 mm beyond the clearance: holding the peg there takes 5 N/mm * 0.2 mm = 1 N
    # across the chamfer, which a press N gives only with N (1 - mu) / (1 + mu) >= 1 N.
    offset = (spec.clearance_mm + 0.2, 0.0)
    light = _press(negatives["hdmi"], hole, offset, force=1.0)
    assert light.hole_index is None
    assert light.depth_mm <= spec.chamfer_mm + 1e-6
    needed = 1.0 * (1.0 + FRICTION) / (1.0 - FRICTION)
    # (The fit keeps a margin of a fraction of a raster cell from the wall, a few per cent.)
    firm = _press(negatives["hdmi"], hole, offset, force=1.2 * needed)
    assert firm.hole_index == hole.index
    # The wrist deflects back towards the hole centre and shows it as a lateral force.
    dx, dy, _ = firm.deflection
    along = np.array([dx, dy]) @ hole.T_world_hole[:2, 0]
    assert along == pytest.approx(-0.2, abs=0.05)
    lateral = np.hypot(firm.wrench[0], firm.wrench[1])
    assert lateral == pytest.approx(5.0 * np.hypot(dx, dy), rel=1e-6)


@pytest.mark.parametrize("name", ["hdmi", "usb-a", "rj45"])
def test_yaw_correction_is_limited_by_the_torque_the_press_makes(
    nuc: Scene, negatives: dict[str, ContactModel], name: str
) -> None:
    hole = nuc.hole(name)
    model = negatives[name]
    # At 1 N, the chamfer's torque on a ~7 mm lever turns the peg by about a quarter of a
    # degree against 0.5 N m/rad: with 0.2 mm of clearance 1 degree goes in, 3 jam.
    assert _press(model, hole, dyaw=math.radians(1.0), force=1.0).hole_index == hole.index
    jammed = _press(model, hole, dyaw=math.radians(3.0), force=1.0)
    assert jammed.hole_index is None
    assert jammed.depth_mm <= hole.spec.chamfer_mm + 1e-6
    # Pressing ten times harder forces 3 degrees in.
    assert _press(model, hole, dyaw=math.radians(3.0), force=10.0).hole_index == hole.index


def test_offset_beyond_the_chamfer_rests_on_the_plate(
    nuc: Scene, negatives: dict[str, ContactModel]
) -> None:
    for name in ("hdmi", "usb-a", "rj45"):
        hole = nuc.hole(name)
        reach = hole.spec.clearance_mm + hole.spec.chamfer_mm
        for offset in ((reach + 0.1, 0.0), (0.0, -(reach + 0.1)), (-1.5, 0.0)):
            state = _press(negatives[name], hole, offset)
            assert state.hole_index is None
            assert state.tip_z == pytest.approx(nuc.plate.top_z)


def test_flipped_usb_a_plug_rests_on_the_tongue(nuc: Scene) -> None:
    hole = nuc.hole("usb-a")
    model = ContactModel(nuc, nuc.peg("usb-a"))
    state = _press(model, hole, dyaw=math.pi, force=15.0)
    # Inside the opening, held by its walls, on the tongue top: in, but never seated.
    assert state.hole_index == hole.index and not state.seated
    assert state.depth_mm == pytest.approx(1.0)


def test_rj45_plug_flipped_stops_on_its_latch(nuc: Scene) -> None:
    plug = nuc.peg("rj45")
    (latch,) = plug.tabs
    model = ContactModel(nuc, plug)
    state = _press(model, nuc.hole("rj45"), dyaw=math.pi, force=15.0)
    # The front of the plug enters until the latch lever, set back 2 mm, meets the panel.
    assert state.hole_index == nuc.hole("rj45").index and not state.seated
    assert state.depth_mm == pytest.approx(latch.height_mm, abs=0.01)
    # The negative of the jack has its latch at the tip: it does not go in at all.
    negative = ContactModel(nuc, peg_for(nuc.hole("rj45").spec))
    state = _press(negative, nuc.hole("rj45"), dyaw=math.pi, force=15.0)
    assert state.hole_index is None and state.depth_mm == pytest.approx(0.0)


def test_usb_c_goes_in_either_way_round_and_dc_at_any_yaw(nuc: Scene) -> None:
    usb_c = ContactModel(nuc, nuc.peg("usb-c"))
    assert _press(usb_c, nuc.hole("usb-c"), dyaw=math.pi, force=15.0).seated
    dc = ContactModel(nuc, nuc.peg("dc-jack"))
    for dyaw in np.linspace(0.0, 2 * math.pi, 5)[:-1] + 0.3:
        assert _press(dc, nuc.hole("dc-jack"), dyaw=float(dyaw), force=15.0).seated


def test_wrong_pegs(nuc: Scene) -> None:
    # A larger peg rests on the plate; a smaller one enters a larger hole but is not seated
    # there: that hole is not its mate.
    hdmi_peg = ContactModel(nuc, nuc.peg("hdmi"))
    assert _press(hdmi_peg, nuc.hole("usb-c")).hole_index is None
    usbc_peg = ContactModel(nuc, nuc.peg("usb-c"))
    state = _press(usbc_peg, nuc.hole("rj45"))
    assert state.hole_index == nuc.hole("rj45").index and not state.seated
    # The USB-C plug's housing stops it at its mating length, on the panel's chamfer.
    mating = nuc.peg("usb-c").seated_depth_mm
    assert mating <= state.depth_mm <= mating + nuc.hole("rj45").spec.chamfer_mm


def test_friction_on_the_plate_limits_the_lateral_force(
    nuc: Scene, negatives: dict[str, ContactModel]
) -> None:
    model = negatives["hdmi"]
    model.reset()
    plate = nuc.plate
    x, y = plate.T_world_plate[:2, 3] + plate.T_world_plate[:2, 1] * 20.0
    top = plate.top_z
    assert model.update(tool_down_pose(x, y, top + 1.0, 0.3)).wrench == pytest.approx(np.zeros(6))
    state = model.update(tool_down_pose(x, y, top - 0.05, 0.3))
    assert state.penetration_mm == pytest.approx(0.05)
    np.testing.assert_allclose(state.wrench, [0.0, 0.0, -0.05 * 40.0, 0.0, 0.0, 0.0], atol=1e-9)
    # Dragged sideways the peg sticks, then slides behind the tool at mu N.
    forces = []
    for dx in np.arange(0.0, 1.0, 0.01):
        state = model.update(tool_down_pose(x + dx, y, top - 0.05, 0.3))
        forces.append(np.hypot(state.wrench[0], state.wrench[1]))
    assert forces[3] < FRICTION * 2.0 - 0.1
    assert forces[-1] == pytest.approx(FRICTION * 2.0, rel=1e-6)
    assert state.tip_z == pytest.approx(top)
    # Off the plate the peg rests on the table.
    assert model.update(tool_down_pose(0.0, -400.0, 1.0, 0.0)).rest_z == pytest.approx(0.0)


def test_walls_hold_the_peg_and_their_friction_resists_sinking(nuc: Scene) -> None:
    hole = nuc.hole("rj45")
    model = ContactModel(nuc, peg_for(hole.spec))
    top = nuc.plate.top_z
    x, y = hole.xy
    model.reset()
    for z in np.arange(top + 0.2, top - 5.0, -0.02):
        state = model.update(tool_down_pose(x, y, z, hole.yaw))
    assert state.hole_index == hole.index and state.depth_mm == pytest.approx(5.0, abs=0.03)
    # Pushed 0.8 mm sideways the peg meets the wall: the wrist deflects by 0.6 mm.
    ux, uy = hole.T_world_hole[:2, 0]
    state = model.update(tool_down_pose(x + 0.8 * ux, y + 0.8 * uy, top - 5.0, hole.yaw))
    lateral = float(np.hypot(state.wrench[0], state.wrench[1]))
    assert lateral == pytest.approx(5.0 * 0.6, abs=0.3)
    assert state.resistance_n == pytest.approx(FRICTION * lateral, abs=0.05)
    # Pressed down, the peg moves only once the spring beats the wall friction.
    state = model.update(tool_down_pose(x + 0.8 * ux, y + 0.8 * uy, top - 5.5, hole.yaw))
    assert -state.wrench[2] == pytest.approx(state.resistance_n, abs=1e-6)
    assert state.depth_mm == pytest.approx(5.5 - state.resistance_n / STIFFNESS, abs=1e-6)
    # Lifted out, it is free again.
    state = model.update(tool_down_pose(x, y, top + 1.0, hole.yaw))
    assert state.hole_index is None and state.wrench == pytest.approx(np.zeros(6))


def test_seating_needs_the_seating_force(nuc: Scene) -> None:
    hole = nuc.hole("usb-a")
    plug = nuc.peg("usb-a")
    seated_depth = plug.seated_depth_mm
    assert seated_depth is not None
    model = ContactModel(nuc, plug)
    band_top = seated_depth - hole.spec.seating_travel_mm
    # Below the seating force (9 N) the plug stops where the spring contacts begin.
    short = _press(model, hole, force=hole.spec.seating_force_n - 1.0)
    assert short.depth_mm == pytest.approx(band_top, abs=0.02)
    assert not short.seated and short.resistance_n == pytest.approx(9.0, abs=0.1)
    home = _press(model, hole, force=12.0)
    assert home.seated and home.depth_mm == pytest.approx(seated_depth, abs=0.01)
    # The negative of a decoy-free scene hole has no spring contacts: no seating force.
    plain = load_scene("printed").holes[0].spec
    assert plain.seating_force_n == 0.0


def test_a_tilted_peg_wedges_and_the_wrist_shows_the_torque(nuc: Scene) -> None:
    hole = nuc.hole("rj45")
    top = nuc.plate.top_z
    x, y = hole.xy
    straight = ContactModel(nuc, peg_for(hole.spec))
    tilted = ContactModel(nuc, peg_for(hole.spec), grasp_tilt_rad=(math.radians(2.5), 0.0))
    depth_free = None
    for model in (straight, tilted):
        model.reset()
        for z in np.arange(top + 0.2, top - 11.0, -0.02):
            state = model.update(tool_down_pose(x, y, z, hole.yaw))
        if model is straight:
            depth_free = state.depth_mm
            assert state.resistance_n == pytest.approx(0.0)
    # 2.5 degrees over 11 mm leans the upper section 0.48 mm: more than the 0.2 mm
    # clearance, so the walls straighten it against the wrist and their friction holds it.
    assert state.resistance_n > 0.5
    assert state.depth_mm < depth_free
    assert np.linalg.norm(state.wrench[3:5]) > 0.001


def test_spiral_with_half_millimetre_pitch_finds_the_hole_at_one_newton(
    nuc: Scene, negatives: dict[str, ContactModel]
) -> None:
    hole = nuc.hole("usb-a")
    model = negatives["usb-a"]
    model.reset()
    top = nuc.plate.top_z
    start = np.array([1.3, -0.9])  # hole-frame estimate error
    pitch = 0.5
    z = top - 1.0 / STIFFNESS  # light contact, 1 N
    theta, found = 0.0, None
    while theta < 10 * 2 * math.pi:
        r = pitch * theta / (2 * math.pi)
        point = start + r * np.array([math.cos(theta), math.sin(theta)])
        x, y = hole.to_world([point])[0]
        state = model.update(tool_down_pose(x, y, z, hole.yaw))
        if state.hole_index is not None:
            found = point
            break
        theta += 0.014 / max(r, 0.05)  # 4 mm/s at a 3.5 ms cycle
    assert found is not None
    assert np.hypot(*found) < hole.spec.clearance_mm + 0.15
    # Once in, the tool descends freely to the floor. The lead-in pushed the peg only until
    # it fit, not to the opening's centre, so it may graze a wall by a micrometre.
    fx, fy = hole.to_world([found])[0]
    state = model.update(tool_down_pose(fx, fy, top - hole.spec.depth_mm, hole.yaw))
    assert state.seated and state.penetration_mm == pytest.approx(0.0, abs=1e-3)


def test_grasp_offset_and_yaw_move_the_mating_tool_pose(nuc: Scene) -> None:
    hole = nuc.hole("usb-a")
    peg: PegSpec = peg_for(hole.spec)
    model = ContactModel(nuc, peg, grasp_offset_mm=(2.0, 0.0), grasp_yaw_rad=math.pi / 2)
    psi = hole.yaw - math.pi / 2
    # The tool stands 2 mm behind the peg along its own yaw direction.
    x, y = hole.xy - 2.0 * np.array([math.cos(psi), math.sin(psi)])
    assert model.peg_pose(tool_down_pose(x, y, 0.0, psi)) == pytest.approx((*hole.xy, hole.yaw))
    top = nuc.plate.top_z
    for z in np.arange(top + 0.2, top - 12.0, -0.05):
        state = model.update(tool_down_pose(x, y, z, psi))
    assert state.seated and state.inserted_hole == hole.index
    model.reset()
    for z in np.arange(top + 0.2, top - 3.0, -0.05):
        state = model.update(tool_down_pose(x, y, z, hole.yaw))
    assert state.hole_index is None


def test_bad_parameters_are_refused(nuc: Scene) -> None:
    with pytest.raises(ValueError, match="friction"):
        ContactModel(nuc, nuc.peg("hdmi"), friction=1.5)
    with pytest.raises(ValueError, match="stiffnesses"):
        ContactModel(nuc, nuc.peg("hdmi"), lateral_stiffness_n_per_mm=0.0)


def _pull(
    model: ContactModel, hole: PlacedHole, z: float, direction: tuple[float, float], reach: float
) -> tuple[float, float]:
    """Moves the setpoint ``reach`` along a hole-frame direction from height ``z``, holding
    the press at 0.5 N as a force controller would; returns how far the peg followed and
    the largest lateral force on the way."""
    start = np.array(model.state.peg_pose[:2]) if model.state else np.zeros(2)
    peak = 0.0
    state = model.state
    for d in np.arange(0.0, reach + 1e-9, 0.01):
        x, y = hole.to_world([(direction[0] * d, direction[1] * d)])[0]
        state = model.update(tool_down_pose(x, y, z, hole.yaw))
        z += (-state.wrench[2] - 0.5) / STIFFNESS
        peak = max(peak, math.hypot(*state.wrench[:2]))
    assert state is not None
    return float(np.linalg.norm(np.array(state.peg_pose[:2]) - start)), peak


@pytest.mark.parametrize("axis", [(1.0, 0.0), (0.0, 1.0)])
def test_a_plug_resting_on_a_larger_openings_lead_in_climbs_it_where_a_mate_holds(
    nuc: Scene, axis: tuple[float, float]
) -> None:
    # The USB-C plug's overmould (12.4 x 6.5) rests on the RJ45 opening's chamfers (12 x
    # 6.8) at the plug's own seated depth. That is no wall: a 2 N pull under a light press
    # climbs the 45 degree lead-in, and the plug slides on.
    plug = nuc.peg("usb-c")
    rj45 = nuc.hole("rj45")
    model = ContactModel(nuc, plug, stiffness_n_per_mm=STIFFNESS)
    pressed = _press(model, rj45, force=12.0)
    assert pressed.hole_index == rj45.index and not pressed.seated
    assert pressed.depth_mm == pytest.approx(plug.seated_depth_mm, abs=0.2)
    z = model.state.tip_z - 0.5 / STIFFNESS if model.state else 0.0
    followed, _ = _pull(model, rj45, z, axis, reach=1.6)
    assert followed > 0.8
    # In its mate the same pull meets the walls within the clearance.
    mate = nuc.hole("usb-c")
    model = ContactModel(nuc, plug, stiffness_n_per_mm=STIFFNESS)
    assert _press(model, mate, force=12.0).seated
    z = model.state.tip_z - 0.5 / STIFFNESS if model.state else 0.0
    followed, peak = _pull(model, mate, z, axis, reach=1.0)
    assert followed < 2 * mate.spec.clearance_mm and peak > 2.0


def test_a_round_peg_is_free_within_a_disc_in_its_mate_and_a_square_in_the_square() -> None:
    # Pushed from the middle, the walls stop the peg where the free set ends along the push:
    # 0.3 mm (less the fit margin) every way in its round mate, 0.42 mm along the diagonals
    # of the square it fits, whose corners are free.
    printed = load_scene("printed", seed=0)
    circle = printed.peg("circle")
    top = printed.plate.top_z
    reach = {}
    for name in ("circle", "square"):
        hole = printed.hole(name)
        model = ContactModel(printed, circle, stiffness_n_per_mm=STIFFNESS)
        state = _press(model, hole, force=2.0)
        assert state.hole_index == hole.index
        assert state.depth_mm == pytest.approx(circle.seated_depth_mm)
        z = top - state.depth_mm - 2.0 / STIFFNESS
        for angle in (0.0, 45.0, 90.0, 135.0, 225.0):
            u = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
            for t in np.linspace(0.0, 1.0, 41):
                x, y = hole.to_world([tuple(t * u)])[0]
                state = model.update(tool_down_pose(x, y, z, hole.yaw))
            reach[name, angle] = float(np.hypot(*(np.array(state.peg_pose[:2]) - hole.xy)))
            x, y = hole.xy
            model.update(tool_down_pose(x, y, z, hole.yaw))
    for angle in (0.0, 45.0, 90.0, 135.0, 225.0):
        assert reach["circle", angle] == pytest.approx(0.28, abs=0.02)
    for angle in (0.0, 90.0):
        assert reach["square", angle] == pytest.approx(0.28, abs=0.02)
    for angle in (45.0, 135.0, 225.0):
        assert reach["square", angle] == pytest.approx(0.28 * math.sqrt(2.0), abs=0.03)
