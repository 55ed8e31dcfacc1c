"""Re-seating on the simulated cell, in lockstep virtual time: a plug that wedges short in its
mate is freed and verified seated; one that is truly blocked is not forced.

The jam is the contact model's own (:mod:`bt_insert.sim.contact`): a plug held tilted in the
gripper needs its section at the plate top to clear the opening's walls too, and where it
does not the walls must straighten it against the wrist's tilt stiffness, a wall force of
``k_tilt * misfit / depth**2`` whose friction the push must beat. Shallow in the opening
that is tens of newtons for hundredths of a millimetre of misfit: a USB-C plug (0.05 mm of
clearance) held 1 degree tilted, pressed by the wrist's lateral preload onto the wall it
leans towards, wedges about 1 mm in, under the full 12 N push. Where in its clearance the
plug stands decides the misfit; a re-seat moves it there.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from bt_insert import blackboard
from bt_insert.behaviours.base import MotionBehaviour
from bt_insert.behaviours.context import Context
from bt_insert.behaviours.insertion import Reseat, Seat, VerifyInserted
from bt_insert.geometry import tool_down_pose
from bt_insert.motion.primitives import GuardedDescend, MoveTo, Primitive
from bt_insert.sim.scene import PlacedHole
from bt_insert.testing import blackboard_values, settle, sim_cell_config, simulated_context
from bt_insert.trees.insertion import create_root

TILT_DEG = (-1.0, 0.0)
"""The plug's tilt in the gripper about the tool's yaw-frame x and y axes: it leans along +y,
twice the realistic grasp tilt's 1 sigma (``sim.errors``)."""
PRELOAD_OFFSET_MM = (0.0, 0.2)
"""Where the tool stands off the opening's centre, in the hole's frame: 0.15 mm beyond the
clearance, towards the side the plug leans to, so the wrist presses it onto that wall."""


@pytest.fixture
def usb_c_cell() -> Iterator[Context]:
    """The NUC back panel with its USB-C plug held tilted, no other error."""
    config = sim_cell_config(
        scene="nuc-backpanel",
        peg="usb-c",
        seed=0,
        sim__preset="ideal",
        sim__peg_grasp_tilt_deg=list(TILT_DEG),
    )
    with simulated_context(config) as context:
        yield context


def _run(context: Context, primitive: Primitive) -> None:
    handle = context.loop.run(primitive)
    while not handle.done:
        context.loop.step(context.config.cycles_per_tick)
    assert handle.status.name == "SUCCEEDED", handle.reason


def _enter(context: Context, hole_name: str, offset_mm: tuple[float, float]) -> PlacedHole:
    """Puts the plug into an opening as the attempt's descent does, and begins the attempt.

    The plate height is the true one (what a touch beside the hole measures on this cell):
    the test is about what comes after the descent.
    """
    truth = context.cell.ground_truth
    hole = truth.scene.hole(hole_name)
    x, y = (float(v) for v in hole.to_world([offset_mm])[0])
    top = truth.scene.plate.top_z
    _run(context, MoveTo(tool_down_pose(x, y, top + 1.0, hole.yaw), context.config))
    _run(context, GuardedDescend(context.config, expected_surface_z_mm=top))
    context.attempts.begin(
        hole_rank=0, hole_index=hole.index, yaw_rank=0, world_yaw=hole.yaw, target_xyz=(x, y, top)
    )
    return hole


def _seating() -> tuple[py_trees.composites.Sequence, Seat, Reseat]:
    seat = Seat(reseat_follows=True)
    reseat = Reseat()
    seating = py_trees.composites.Selector("Seating", memory=True, children=[seat, reseat])
    root = py_trees.composites.Sequence("Seat And Verify", memory=True)
    root.add_children([seating, VerifyInserted()])
    return root, seat, reseat


def _tick_watching_force(root: py_trees.behaviour.Behaviour, context: Context) -> float:
    """Ticks until done, one control cycle at a time; returns the largest true force."""
    tree = py_trees.trees.BehaviourTree(root)
    tree.setup(context=context)
    peak = 0.0
    for _ in range(20_000):
        tree.tick()
        if root.status in (Status.SUCCESS, Status.FAILURE):
            return peak
        for _ in range(context.config.cycles_per_tick):
            context.loop.step(1)
            peak = max(peak, float(np.linalg.norm(context.cell.ground_truth.wrench[:3])))
    raise AssertionError(f"{root.name} did not end")


def test_a_tilted_plug_wedged_short_is_freed_by_a_re_seat_and_verified_seated(
    usb_c_cell: Context,
) -> None:
    context = usb_c_cell
    top = _enter(context, "usb-c", PRELOAD_OFFSET_MM).top_z
    root, seat, reseat = _seating()
    with blackboard_values(contact_height_mm=top):
        peak = _tick_watching_force(root, context)
        record = blackboard.read_value("attempts")[-1]
    assert _blocked_mm(seat.feedback_message) == pytest.approx(
        1.0, abs=0.3
    ) and "short of the insertion depth" in (seat.feedback_message)
    assert root.status == Status.SUCCESS, reseat.feedback_message
    assert reseat.feedback_message.startswith("re-seat 1 freed the plug")
    assert context.cell.ground_truth.inserted_hole is not None
    assert context.cell.ground_truth.inserted_hole.name == "usb-c"
    assert record.outcome == "inserted"
    assert record.reseats == 1 and record.reseat_freed is True
    assert record.seat_depth_mm == pytest.approx(6.5, abs=0.5)
    # The summary carries them through the record's serialisation.
    summary = json.loads(json.dumps(record.to_dict()))
    assert summary["reseats"] == 1 and summary["reseat_freed"] is True
    seat_config = context.config.insertion.seat
    assert peak <= seat_config.force_n + seat_config.force_tolerance_n
    assert record.peak_force_n < context.config.safety.max_force_n


def test_lifting_and_pushing_again_alone_does_not_free_it(usb_c_cell: Context) -> None:
    # Without the re-centring (an infinitely stiff wrist reads as no deflection) and the
    # wiggle, a re-seat only repeats the push: the plug stays wedged. The jam is real, and
    # what frees it is the plug moved within its clearance.
    context = usb_c_cell
    seat_config = context.config.insertion.seat
    seat_config.reseat_wiggle_mm = 0.0
    seat_config.reseat_stiffness_n_per_mm = 10_000.0
    top = _enter(context, "usb-c", PRELOAD_OFFSET_MM).top_z
    root, _, reseat = _seating()
    with blackboard_values(contact_height_mm=top):
        _tick_watching_force(root, context)
        record = blackboard.read_value("attempts")[-1]
    assert root.status == Status.FAILURE
    assert reseat.feedback_message.startswith("after 1 re-seat: blocked ")
    assert _blocked_mm(reseat.feedback_message) == pytest.approx(1.0, abs=0.3)
    assert record.outcome == "seat" and record.reseats == 1 and record.reseat_freed is False
    assert context.cell.ground_truth.inserted_hole is None


def test_a_plug_blocked_in_a_wrong_opening_is_not_forced_past_its_re_seats() -> None:
    # The USB-C plug drops into the larger HDMI opening and lands on its tongue, which no
    # slot of the plug can take: every re-seat ends on it again, under the bounded push.
    config = sim_cell_config(
        scene="nuc-backpanel",
        peg="usb-c",
        seed=0,
        sim__preset="ideal",
        insertion__seat__reseat_attempts=3,
    )
    with simulated_context(config) as context:
        hole = _enter(context, "hdmi", (0.0, 0.0))
        root, seat, reseat = _seating()
        with blackboard_values(contact_height_mm=hole.top_z):
            peak = _tick_watching_force(root, context)
            record = blackboard.read_value("attempts")[-1]
        truth = context.cell.ground_truth
        assert root.status == Status.FAILURE
        assert "short of the insertion depth" in seat.feedback_message
        assert reseat.feedback_message.startswith("after 3 re-seats: blocked ")
        assert _blocked_mm(reseat.feedback_message) == pytest.approx(1.0, abs=0.3)
        assert record.outcome == "seat" and record.reseats == 3
        assert record.reseat_freed is False
        assert truth.inserted_hole is None and truth.state is not None
        # Still on the tongue (1.2 mm down), never lifted out of the opening.
        assert truth.state.hole_index == hole.index
        assert truth.depth_mm == pytest.approx(1.2, abs=0.05)
        seat_config = config.insertion.seat
        assert peak <= seat_config.force_n + seat_config.force_tolerance_n
        assert record.peak_force_n < config.safety.max_force_n
        assert context.loop.safety_fault is None


def test_a_push_that_ended_the_attempt_leaves_nothing_to_re_seat() -> None:
    # Told the plug seats 3 mm in, the push sees it go past that depth (as in an opening
    # larger than its mate): the push ends the attempt, and the re-seat fails unmoved.
    config = sim_cell_config(
        scene="nuc-backpanel",
        peg="usb-c",
        seed=0,
        sim__preset="ideal",
        insertion__seat__depth_mm=3.0,
    )
    with simulated_context(config) as context:
        hole = _enter(context, "usb-c", (0.0, 0.0))
        root, seat, reseat = _seating()
        with blackboard_values(contact_height_mm=hole.top_z):
            _tick_watching_force(root, context)
            record = blackboard.read_value("attempts")[-1]
        assert root.status == Status.FAILURE
        assert "past the insertion depth" in seat.feedback_message
        assert reseat.feedback_message == "nothing to re-seat: the push ended the attempt"
        assert reseat.handle is None
        assert record.outcome == "seat" and record.reseats == 0 and record.reseat_freed is None


def test_a_preempted_re_seat_stops_the_robot(usb_c_cell: Context) -> None:
    context = usb_c_cell
    top = _enter(context, "usb-c", PRELOAD_OFFSET_MM).top_z
    root, _, reseat = _seating()
    with blackboard_values(contact_height_mm=top):
        tree = py_trees.trees.BehaviourTree(root)
        tree.setup(context=context)
        for _ in range(5000):
            tree.tick()
            context.loop.step(context.config.cycles_per_tick)
            if reseat.status == Status.RUNNING and context.loop.moving:
                break
        assert reseat.status == Status.RUNNING
        root.stop(Status.INVALID)
    assert isinstance(reseat, MotionBehaviour) and reseat.handle is not None
    assert reseat.handle.status.name == "CANCELLED"
    assert reseat.feedback_message == "preempted: motion cancelled"
    settle(context, max_cycles=500)


def test_the_tree_follows_each_seat_push_with_its_re_seats() -> None:
    config = sim_cell_config(insertion__n_id=1, insertion__n_se2=1)
    names = [b.name for b in create_root(config).iterate()]
    assert "Seating 1 1" in names and "Seat 1 1" in names and "Reseat 1 1" in names
    assert all(re.fullmatch(r"[A-Za-z0-9 ]+", name) for name in names)
    config.insertion.seat.reseat_attempts = 0
    names = [b.name for b in create_root(config).iterate()]
    assert "Seat 1 1" in names and "Reseat 1 1" not in names and "Seating 1 1" not in names


def _blocked_mm(message: str) -> float:
    """The depth a 'blocked X mm below the contact height' message reports (the tip's)."""
    return float(message.split("blocked ", 1)[1].split(" mm", 1)[0])
