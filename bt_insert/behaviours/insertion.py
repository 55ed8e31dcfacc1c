"""Insertion behaviours: retract, approach, contact, spiral search, seating and verification.

Approach begins an :class:`~bt_insert.records.AttemptRecord` through the context's
:class:`~bt_insert.behaviours.attempts.AttemptLog`; the later steps report into it, so the
runner can report every attempt with its hole, yaw and how it ended.

Success is claimed only from what the cell observes: after the spiral the peg has merely
*entered* an opening; Seat pushes it home under a bounded force, and Verify Inserted asks
that it reached the plug's insertion depth and that a small lateral wiggle meets the
walls (:mod:`bt_insert.motion.depth` holds the one definition of both depths).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

from py_trees.common import Status

from bt_insert import blackboard
from bt_insert.behaviours.base import ContextBehaviour, MotionBehaviour
from bt_insert.behaviours.beliefs import demotion, peg_position
from bt_insert.behaviours.context import Context
from bt_insert.belief import BeliefEstimate, spiral_radius
from bt_insert.cell import Cell
from bt_insert.config import Config, InsertionConfig
from bt_insert.errors import InputError
from bt_insert.geometry import tool_down_pose, tool_yaw, wrap_angle
from bt_insert.motion.control_loop import MotionHandle
from bt_insert.motion.depth import (
    depth_reference,
    drop_below_contact,
    is_past_depth,
    is_seated,
    is_short,
    uncompressed_drop,
)
from bt_insert.motion.fit import judge_fit, mate_free_set, travel_limits
from bt_insert.motion.primitives import (
    GuardedDescend,
    MoveTo,
    Primitive,
    SeatPush,
    SpiralSearch,
    Wiggle,
    transit_floor_z_mm,
)
from bt_insert.motion.primitives import Reseat as ReseatPrimitive
from bt_insert.motion.primitives import Retract as RetractPrimitive
from bt_insert.motion.spiral import ArchimedeanSpiral
from bt_insert.perception.in_hand import corrected_tool_target
from bt_insert.perception.localisation import HoleCandidate
from bt_insert.perception.touch import plate_height_from_neighbour, touch_point
from bt_insert.records import AttemptRecord


def nearest_equivalent_yaw(target: float, current: float) -> float:
    """The representation of ``target`` (mod 2 pi) closest to ``current``.

    Args:
        target: Desired yaw in radians.
        current: Present yaw in radians.

    Returns:
        ``current + wrap(target - current)``, so the tool turns the short way.
    """
    return current + wrap_angle(target - current)


def insertion_depth(config: Config, cell: Cell) -> float | None:
    """The held plug's insertion depth: ``insertion.seat.depth_mm``, else the cell's figure.

    Args:
        config: Full configuration.
        cell: The cell.

    Returns:
        The depth in mm, or None when neither knows it.
    """
    configured = config.insertion.seat.depth_mm
    return configured if configured is not None else cell.peg_seated_depth_mm


def _required_insertion_depth(context: Context) -> float:
    depth = insertion_depth(context.config, context.cell)
    if depth is None:
        raise InputError(
            "insertion.seat.depth_mm is not set and the cell does not know the held plug's "
            "insertion depth: seating cannot be verified"
        )
    return depth


class AttemptStep(MotionBehaviour):
    """A motion step of an insertion attempt: its failure ends the running attempt.

    Every step reports the largest force its primitive read into the attempt's
    ``peak_force_n``.

    Attributes:
        step: The attempt's outcome when this step fails (``approach``, ``contact``, ...);
            a failure caused by a safety rule is recorded as ``safety`` instead.
    """

    step: ClassVar[str]

    def report_peak(self) -> None:
        """Raises the running attempt's peak force to this step's, if higher."""
        record = self.context.attempts.running()
        if record is not None and self.handle is not None:
            peak = max(record.peak_force_n, float(self.handle.metrics.peak_force_n))
            self.context.attempts.report(peak_force_n=peak)

    def on_failure(self, reason: str) -> None:
        """Ends the running attempt with this step (or ``safety``) as its outcome."""
        self.report_peak()
        safety = self.handle is not None and self.handle.safety
        self.context.attempts.close("safety" if safety else self.step, reason)


class Retract(MotionBehaviour):
    """Backs the tool straight up to the safe height above the plate before an attempt."""

    def __init__(self, name: str = "Retract") -> None:
        super().__init__(name)
        self.board = blackboard.attach(self, read=("candidates",))

    def make_primitive(self) -> Primitive:
        """A Retract to ``retract_height_mm`` above the highest candidate (or stays higher)."""
        config = self.context.config
        candidates = self.board.candidates
        if not candidates:
            raise InputError("no hole candidates: no plate height to retract above")
        plate_z = max(float(c.centroid_world[2]) for c in candidates)
        current_z = float(self.context.cell.robot.read_pose()[2, 3])
        target_z = max(current_z, plate_z + config.insertion.retract_height_mm)
        return RetractPrimitive(target_z, config, absolute=True)


def _transit_floor(candidates: Sequence[HoleCandidate], insertion: InsertionConfig) -> float:
    return transit_floor_z_mm((float(c.centroid_world[2]) for c in candidates), insertion)


def _ranked_candidate_index(board: blackboard.SchemaClient, hole_rank: int) -> int:
    ranking = board.hole_ranking
    if hole_rank >= len(ranking):
        raise InputError(f"no hole of rank {hole_rank + 1}: only {len(ranking)} ranked")
    return int(ranking[hole_rank])


class MoveBeside(MotionBehaviour):
    """Moves the peg above a point of the plate beside a hole, to touch it there.

    The point is ``insertion.touch.offset_mm`` off the hole's edge and as clear of every
    detected hole (:func:`~bt_insert.perception.touch.touch_point`); the peg stops
    ``insertion.plate_clearance_mm`` above perception's plate height, so a plate higher
    than perceived is met by the guarded touch, not by this move. Fails, and the attempts
    keep perception's height, when every side of the hole is crowded.

    Args:
        hole_rank: Rank of the hole (0 = best).
        name: Behaviour name.
    """

    def __init__(self, hole_rank: int, name: str | None = None) -> None:
        super().__init__(name or f"Move Beside {hole_rank + 1}")
        self.hole_rank = hole_rank
        self.board = blackboard.attach(self, read=("hole_ranking", "candidates"))

    def make_primitive(self) -> Primitive:
        """A MoveTo above the touch point, keeping the tool's yaw."""
        insertion = self.context.config.insertion
        touch = insertion.touch
        index = _ranked_candidate_index(self.board, self.hole_rank)
        candidates = self.board.candidates
        point = touch_point(candidates, index, touch.offset_mm)
        if point is None:
            raise InputError(
                f"no spot of the plate {touch.offset_mm:.1f} mm clear of the detected holes "
                f"beside hole {index}: its attempts use perception's plate height"
            )
        z = float(candidates[index].centroid_world[2]) + insertion.plate_clearance_mm
        yaw = tool_yaw(self.context.cell.robot.read_pose())
        self.feedback_message = f"beside hole {index} at ({point[0]:.1f}, {point[1]:.1f}) mm"
        return MoveTo(
            tool_down_pose(*point, z, yaw),
            self.context.config,
            transit_floor_z_mm=_transit_floor(candidates, insertion),
        )


class TouchPlate(MotionBehaviour):
    """Lowers the peg onto the plate beside a hole and records the height it touched.

    The force-guarded descent looks ``insertion.plate_clearance_mm`` below perception's
    plate height. A touch farther than that from it is not the plate (clutter, an opening)
    and fails; so does no touch at all (the point is off the plate). Either way the
    attempts at the hole keep perception's height. Writes ``plate_heights``.

    Args:
        hole_rank: Rank of the hole (0 = best).
        name: Behaviour name.
    """

    def __init__(self, hole_rank: int, name: str | None = None) -> None:
        super().__init__(name or f"Touch Plate {hole_rank + 1}")
        self.hole_rank = hole_rank
        self.board = blackboard.attach(
            self, read=("hole_ranking", "candidates", "plate_heights"), write=("plate_heights",)
        )
        self._index = -1
        self._perceived = math.nan

    def make_primitive(self) -> Primitive:
        """A GuardedDescend without an expected surface: only a touch ends it."""
        # The hole is resolved before moving: missing inputs fail the touch at once.
        self._index = _ranked_candidate_index(self.board, self.hole_rank)
        self._perceived = float(self.board.candidates[self._index].centroid_world[2])
        clearance = self.context.config.insertion.plate_clearance_mm
        return GuardedDescend(
            self.context.config, name="TouchPlate", search_depth_mm=2.0 * clearance
        )

    def progress(self, handle: MotionHandle) -> str:
        """Feedback while descending."""
        return f"descending, peak {handle.metrics.peak_force_n:.2f} N"

    def on_success(self, handle: MotionHandle) -> Status:
        """Records the touched height, or fails when it is too far from perception's."""
        height = handle.metrics.contact_height_mm
        if height is None:
            raise RuntimeError(f"{handle.name} succeeded without a contact height")
        index, perceived = self._index, self._perceived
        tolerance = self.context.config.insertion.plate_clearance_mm
        if abs(height - perceived) > tolerance:
            self.feedback_message = (
                f"touched at z {height:.2f} mm, {height - perceived:+.2f} mm from perception's "
                f"plate height (insertion.plate_clearance_mm {tolerance:.1f}): not the plate"
            )
            return Status.FAILURE
        heights = dict(self.board.plate_heights) if self.board.exists("plate_heights") else {}
        heights[index] = float(height)
        self.board.plate_heights = heights
        self.feedback_message = (
            f"plate at z {height:.2f} mm beside hole {index}, "
            f"{height - perceived:+.2f} mm from perception's height"
        )
        return Status.SUCCESS


def _tool_xy(cell: Cell) -> tuple[float, float]:
    pose = cell.robot.read_pose()
    return float(pose[0, 3]), float(pose[1, 3])


def _earlier_rim(records: list[AttemptRecord], hole_index: int) -> float | None:
    """The rim height the latest earlier attempt at the hole felt, if one did."""
    for record in reversed(records):
        if record.hole_index == hole_index and record.rim_height_mm is not None:
            return record.rim_height_mm
    return None


class HoleOpen(ContextBehaviour):
    """Fails when the evidence of earlier attempts says the hole is not the peg's mate.

    A plug that went past its seated depth, or sits at it looser than its mate allows,
    entered a larger opening (:func:`~bt_insert.behaviours.beliefs.demotion`): the
    remaining yaws at that hole are skipped and the tree moves on to the next hole.

    Args:
        hole_rank: Rank of the hole (0 = best).
        name: Behaviour name.
    """

    def __init__(self, hole_rank: int, name: str | None = None) -> None:
        super().__init__(name or f"Hole {hole_rank + 1} Open")
        self.hole_rank = hole_rank
        self.board = blackboard.attach(self, read=("hole_ranking",))

    def update(self) -> Status:
        """SUCCESS unless an earlier attempt at the hole demoted it."""
        index = _ranked_candidate_index(self.board, self.hole_rank)
        reason = demotion(index, self.context.attempts.records())
        if reason is None:
            self.feedback_message = f"hole {index}: no evidence against it"
            return Status.SUCCESS
        self.feedback_message = f"hole {index} demoted: {reason}"
        return Status.FAILURE


class PlateFromNeighbour(ContextBehaviour):
    """Takes a hole's plate height from a touch beside a nearby hole, skipping its own touch.

    Succeeds, writing ``plate_heights``, when a hole within
    ``insertion.touch.reuse_within_mm`` was touched
    (:func:`~bt_insert.perception.touch.plate_height_from_neighbour`); fails otherwise, and
    the plate is touched beside this hole.

    Args:
        hole_rank: Rank of the hole (0 = best).
        name: Behaviour name.
    """

    def __init__(self, hole_rank: int, name: str | None = None) -> None:
        super().__init__(name or f"Plate From Neighbour {hole_rank + 1}")
        self.hole_rank = hole_rank
        self.board = blackboard.attach(
            self, read=("hole_ranking", "candidates", "plate_heights"), write=("plate_heights",)
        )

    def update(self) -> Status:
        """SUCCESS with the carried height, FAILURE without a touched neighbour in reach."""
        index = _ranked_candidate_index(self.board, self.hole_rank)
        heights = dict(self.board.plate_heights) if self.board.exists("plate_heights") else {}
        within = self.context.config.insertion.touch.reuse_within_mm
        carried = plate_height_from_neighbour(self.board.candidates, heights, index, within)
        if carried is None:
            self.feedback_message = f"no plate touched within {within:.0f} mm of hole {index}"
            return Status.FAILURE
        neighbour, height = carried
        heights[index] = height
        self.board.plate_heights = heights
        self.feedback_message = (
            f"plate at z {height:.2f} mm at hole {index}, from the touch beside hole {neighbour}"
        )
        return Status.SUCCESS


@dataclass(frozen=True)
class _ApproachTarget:
    hole_index: int
    xyz: tuple[float, float, float]
    yaw: float
    peg_yaw: float
    tool_xy: tuple[float, float]
    corrected: bool
    touched: bool


def _touched_plate_height(board: blackboard.SchemaClient, index: int) -> float | None:
    """The plate height the peg touched beside candidate ``index``, if it did."""
    heights = board.plate_heights if board.exists("plate_heights") else {}
    height = heights.get(index)
    return None if height is None else float(height)


def _hover_height(target: _ApproachTarget, insertion: InsertionConfig) -> float:
    """Where the approach stops above the plate: near a touched one, clear of a perceived one."""
    clearance = insertion.approach_height_mm if target.touched else insertion.plate_clearance_mm
    return target.xyz[2] + clearance


class Approach(AttemptStep):
    """Begins an attempt and moves the peg above a hole at one yaw hypothesis.

    Above a plate height the peg touched (``plate_heights``) it stops
    ``approach_height_mm`` up; above one only perceived, ``plate_clearance_mm`` up, so
    that a plate higher than perceived is met by the force-guarded descent that follows
    and never by this position-controlled move.

    With an in-hand estimate (``in_hand``) the tool goes where it puts the peg, not itself,
    over the hole at the hypothesis' yaw; without one (peg views from files) the tool goes
    over the hole and the feedback says so.

    Args:
        hole_rank: Rank of the hole (0 = best).
        yaw_rank: Rank of the yaw hypothesis for that hole (0 = best).
        name: Behaviour name.
    """

    step = "approach"

    def __init__(self, hole_rank: int, yaw_rank: int, name: str | None = None) -> None:
        super().__init__(name or f"Approach {hole_rank + 1} {yaw_rank + 1}")
        self.hole_rank = hole_rank
        self.yaw_rank = yaw_rank
        self.board = blackboard.attach(
            self,
            read=("yaw_hypotheses", "hole_ranking", "candidates", "in_hand", "plate_heights"),
        )
        self._target: _ApproachTarget | None = None
        self._estimate: BeliefEstimate | None = None

    def initialise(self) -> None:
        """Resolves the hole and yaw, begins the attempt, then starts the move."""
        self._target = None
        self._estimate = None
        target = self._resolve()
        self.context.attempts.begin(
            hole_rank=self.hole_rank,
            hole_index=target.hole_index,
            yaw_rank=self.yaw_rank,
            world_yaw=wrap_angle(target.yaw),
            target_xyz=target.xyz,
        )
        above = _hover_height(target, self.context.config.insertion)
        spiral = self.context.config.insertion.spiral
        radius = spiral.max_radius_mm
        if spiral.sizing == "belief" and self._estimate is not None:
            radius = spiral_radius(
                self._estimate, spiral.coverage_sigmas, spiral.min_radius_mm, spiral.max_radius_mm
            )
        self.context.attempts.report(
            peg_yaw=wrap_angle(target.peg_yaw),
            tool_xyz=(*target.tool_xy, above),
            in_hand_corrected=target.corrected,
            belief_before=self._estimate,
            search_radius_mm=radius,
        )
        self._target = target
        super().initialise()

    def make_primitive(self) -> Primitive:
        """A MoveTo above the hole at the hypothesis' yaw."""
        target = self._target
        if target is None:
            raise RuntimeError(f"{self.name}: make_primitive() outside initialise()")
        above = _hover_height(target, self.context.config.insertion)
        pose = tool_down_pose(*target.tool_xy, above, target.yaw)
        self.feedback_message = (
            f"to hole {target.hole_index} at {math.degrees(wrap_angle(target.yaw)):.1f} deg, "
            + ("corrected for the peg in hand" if target.corrected else "no in-hand estimate")
            + ("" if target.touched else ", above perception's plate height")
        )
        config = self.context.config
        floor = _transit_floor(self.board.candidates, config.insertion)
        return MoveTo(pose, config, transit_floor_z_mm=floor)

    def on_failure(self, reason: str) -> None:
        """Ends the attempt, if this approach began one."""
        if self._target is not None:
            super().on_failure(reason)

    def _belief_mean(self, index: int) -> tuple[float, float]:
        beliefs = self.context.hole_beliefs
        estimate = beliefs.estimate(index, self.context.attempts.records())
        self._estimate = estimate
        return estimate.mode_xy_mm

    def _resolve(self) -> _ApproachTarget:
        hypotheses = self.board.yaw_hypotheses.get(self.hole_rank, [])
        if self.yaw_rank >= len(hypotheses):
            raise InputError(
                f"no yaw hypothesis {self.yaw_rank + 1} for hole rank {self.hole_rank + 1}"
            )
        index = _ranked_candidate_index(self.board, self.hole_rank)
        z = float(self.board.candidates[index].centroid_world[2])
        x, y = self._belief_mean(index)
        touched = _touched_plate_height(self.board, index)
        z = z if touched is None else touched
        estimate = self.board.in_hand if self.board.exists("in_hand") else None
        peg_yaw = hypotheses[self.yaw_rank].world_yaw
        tool_x, tool_y, yaw = corrected_tool_target((x, y), peg_yaw, estimate)
        yaw = nearest_equivalent_yaw(yaw, tool_yaw(self.context.cell.robot.read_pose()))
        return _ApproachTarget(
            index,
            (x, y, z),
            yaw,
            peg_yaw,
            (tool_x, tool_y),
            estimate is not None,
            touched is not None,
        )


class Contact(AttemptStep):
    """Lowers under the stiffness law until the contact force is reached.

    Contact is detected by force, never by reaching a believed height. Only a plate height
    the peg touched beside the hole is trusted as the surface: a well-aimed peg may then
    enter without touching the plate, and the descent ends as contact at that height.
    Above a perceived plate the descent looks ``2 * plate_clearance_mm`` deep and ends
    only on a touch. Writes ``contact_height_mm``: the touched plate height when there is
    one (every depth is judged from the plate), else the height where contact was made.
    """

    step = "contact"

    def __init__(self, name: str = "Contact") -> None:
        super().__init__(name)
        self.board = blackboard.attach(
            self, read=("attempts", "plate_heights"), write=("contact_height_mm",)
        )
        self._plate: float | None = None
        self._earlier_rim: float | None = None

    def make_primitive(self) -> Primitive:
        """A GuardedDescend, knowing the plate height at the running attempt's hole if touched."""
        record = self.context.attempts.require_running()
        config = self.context.config
        self._plate = _touched_plate_height(self.board, record.hole_index)
        self._earlier_rim = _earlier_rim(self.context.attempts.records()[:-1], record.hole_index)
        if self._plate is not None:
            return GuardedDescend(config, expected_surface_z_mm=self._plate)
        return GuardedDescend(config, search_depth_mm=2.0 * config.insertion.plate_clearance_mm)

    def progress(self, handle: MotionHandle) -> str:
        """Feedback while descending."""
        return f"descending, peak {handle.metrics.peak_force_n:.2f} N"

    def on_success(self, handle: MotionHandle) -> Status:
        """Stores the depth reference on the blackboard, and what was felt in the attempt."""
        height = handle.metrics.contact_height_mm
        if height is None:
            raise RuntimeError(f"{handle.name} succeeded without a contact height")
        self.report_peak()
        entered = handle.metrics.entered
        rim = None if entered else height
        reference = depth_reference(
            rim,
            self._earlier_rim,
            self._plate,
            height,
            self.context.config.insertion.touch.reference_band_mm,
        )
        self.board.contact_height_mm = reference.height_mm
        changes: dict[str, object] = {}
        if entered:
            changes["entry_xy_mm"] = _tool_xy(self.context.cell)
        self.context.attempts.report(
            contact_height_mm=height,
            rim_height_mm=rim,
            reference_height_mm=reference.height_mm,
            reference_source=reference.source,
            **changes,
        )
        self.feedback_message = (
            f"z={height:.2f} mm: {handle.reason}; depths from the {reference.source} "
            f"at z {reference.height_mm:.2f} mm"
        )
        return Status.SUCCESS


class Spiral(AttemptStep):
    """Archimedean spiral search in light contact until the peg drops in.

    The spiral reaches the radius the attempt was sized to (``search_radius_mm``, from
    the hole's belief) at the pitch of ``insertion.spiral``. The rim height it felt while
    sliding refines the depth reference (:func:`~bt_insert.motion.depth.depth_reference`);
    where it was centred, where it paused and where the peg entered go into the attempt,
    the evidence the next attempt at the hole starts from.
    """

    step = "spiral"

    def __init__(self, name: str = "Spiral") -> None:
        super().__init__(name)
        self.board = blackboard.attach(
            self,
            read=("contact_height_mm", "plate_heights", "attempts"),
            write=("contact_height_mm",),
        )

    def make_primitive(self) -> Primitive:
        """A SpiralSearch from the contact height, as wide as the attempt was sized."""
        config = self.context.config
        record = self.context.attempts.running()
        spiral = None
        radius = None if record is None else record.search_radius_mm
        if radius is not None:
            spiral = ArchimedeanSpiral(radius, radius / config.insertion.spiral.pitch_mm)
        return SpiralSearch(float(self.board.contact_height_mm), config, spiral=spiral)

    def progress(self, handle: MotionHandle) -> str:
        """Feedback while searching."""
        metrics = handle.metrics
        return f"r={metrics.spiral_radius_mm:.2f} mm, {metrics.spiral_turns:.1f} turns"

    def _report_metrics(self) -> None:
        if self.handle is None:
            return
        self.report_peak()
        metrics = self.handle.metrics
        changes: dict[str, object] = {
            "spiral_radius_mm": float(metrics.spiral_radius_mm),
            "spiral_turns": float(metrics.spiral_turns),
            "spiral_centre_xy_mm": metrics.centre_xy_mm,
            "pause_xy_mm": metrics.pause_xy_mm,
        }
        record = self.context.attempts.running()
        if metrics.entered:
            changes["entry_xy_mm"] = _tool_xy(self.context.cell)
        if metrics.rim_height_mm is not None and record is not None:
            changes["rim_height_mm"] = metrics.rim_height_mm
            reference = depth_reference(
                metrics.rim_height_mm,
                None,
                _touched_plate_height(self.board, record.hole_index),
                float(self.board.contact_height_mm),
                self.context.config.insertion.touch.reference_band_mm,
            )
            if reference.source == "rim":
                self.board.contact_height_mm = reference.height_mm
                changes["reference_height_mm"] = reference.height_mm
                changes["reference_source"] = reference.source
        self.context.attempts.report(**changes)

    def on_success(self, handle: MotionHandle) -> Status:
        """Records how far the spiral went, what it felt, and refines the depth reference."""
        self._report_metrics()
        self.feedback_message = f"dropped in after {handle.metrics.spiral_turns:.2f} turns"
        return Status.SUCCESS

    def on_failure(self, reason: str) -> None:
        """Records how far the spiral went and ends the attempt."""
        self._report_metrics()
        super().on_failure(reason)


class Seat(AttemptStep):
    """Pushes the entered peg home with a force-limited press (see :class:`SeatPush`).

    Args:
        name: Behaviour name.
        reseat_follows: A :class:`Reseat` runs after this push fails: a push that stops
            short of the insertion depth (:func:`~bt_insert.motion.depth.is_short`) then
            leaves the attempt running for it to end.
    """

    step = "seat"

    def __init__(self, name: str = "Seat", reseat_follows: bool = False) -> None:
        super().__init__(name)
        self.reseat_follows = reseat_follows
        self.board = blackboard.attach(self, read=("contact_height_mm",))
        self._expected = math.nan

    def make_primitive(self) -> Primitive:
        """A SeatPush from the contact height to the plug's insertion depth."""
        self._expected = _required_insertion_depth(self.context)
        return SeatPush(float(self.board.contact_height_mm), self._expected, self.context.config)

    def progress(self, handle: MotionHandle) -> str:
        """Feedback while pushing."""
        return f"{handle.metrics.depth_mm or 0.0:.2f} mm in"

    def _report_metrics(self) -> None:
        if self.handle is not None:
            self.report_peak()
            metrics = self.handle.metrics
            self.context.attempts.report(
                seat_depth_mm=metrics.depth_mm, seating_force_n=metrics.seating_force_n
            )

    def on_success(self, handle: MotionHandle) -> Status:
        """Records the depth and the force it took."""
        self._report_metrics()
        self.feedback_message = handle.reason
        return Status.SUCCESS

    def on_failure(self, reason: str) -> None:
        """Records the depth and the force, and ends the attempt unless a re-seat follows
        (a plug past its seated depth marks the opening as not its mate)."""
        self._report_metrics()
        depth = None if self.handle is None else self.handle.metrics.depth_mm
        expected = insertion_depth(self.context.config, self.context.cell)
        if (
            depth is not None
            and expected is not None
            and is_past_depth(depth, expected, self.context.config.insertion.seat)
        ):
            self.context.attempts.report(
                wrong_opening=f"the plug went {depth:.2f} mm in, past its seated depth "
                f"{expected:.2f} mm: a larger opening than its mate"
            )
        if not self._left_to_reseat():
            super().on_failure(reason)

    def _left_to_reseat(self) -> bool:
        handle = self.handle
        if not self.reseat_follows or handle is None or handle.safety:
            return False
        depth = handle.metrics.depth_mm
        seat = self.context.config.insertion.seat
        return depth is not None and is_short(depth, self._expected, seat)


class Reseat(AttemptStep):
    """Lifts, re-centres, wiggles and pushes again a plug the seat push left short, a bounded
    number of times (``insertion.seat.reseat_attempts``; see
    :class:`~bt_insert.motion.primitives.Reseat`).

    It follows a :class:`Seat` built with ``reseat_follows``: when that push ended the
    attempt (past the insertion depth, a safety fault) there is nothing to re-seat and it
    fails without moving. Records how many re-seats it made (``reseats``) and whether one
    freed the plug (``reseat_freed``), with the depth and force of the last push.
    """

    step = "seat"

    def __init__(self, name: str = "Reseat") -> None:
        super().__init__(name)
        self.board = blackboard.attach(self, read=("contact_height_mm",))
        self._skipped = False

    def initialise(self) -> None:
        """Starts the re-seats, unless the push already ended the attempt."""
        self.handle = None
        # The input first: a re-seat ticked without a contact height names it.
        float(self.board.contact_height_mm)
        self._skipped = self.context.attempts.running() is None
        if not self._skipped:
            super().initialise()

    def update(self) -> Status:
        """Polls the re-seats; fails at once when there is nothing to re-seat."""
        if self._skipped:
            self.feedback_message = "nothing to re-seat: the push ended the attempt"
            return Status.FAILURE
        return super().update()

    def make_primitive(self) -> Primitive:
        """A Reseat from the contact height to the plug's insertion depth."""
        depth = _required_insertion_depth(self.context)
        contact = float(self.board.contact_height_mm)
        return ReseatPrimitive(contact, depth, self.context.config)

    def progress(self, handle: MotionHandle) -> str:
        """Feedback while re-seating."""
        metrics = handle.metrics
        attempts = self.context.config.insertion.seat.reseat_attempts
        return f"re-seat {metrics.reseats} of {attempts}: {metrics.depth_mm or 0.0:.2f} mm in"

    def _report(self, freed: bool) -> None:
        if self.handle is not None:
            self.report_peak()
            metrics = self.handle.metrics
            self.context.attempts.report(
                reseats=metrics.reseats,
                reseat_freed=freed,
                seat_depth_mm=metrics.depth_mm,
                seating_force_n=metrics.seating_force_n,
            )

    def on_success(self, handle: MotionHandle) -> Status:
        """Records the re-seats, the one that freed the plug included."""
        self._report(freed=True)
        self.feedback_message = handle.reason
        return Status.SUCCESS

    def on_failure(self, reason: str) -> None:
        """Records the re-seats and ends the attempt (which it left alone when skipped)."""
        if not self._skipped:
            self._report(freed=False)
            super().on_failure(reason)


class VerifyInserted(AttemptStep):
    """Confirms the peg is seated: at the plug's insertion depth, and held by its mate's walls.

    The depth is the measured drop below the contact height
    (:func:`~bt_insert.motion.depth.is_seated`) where the probe ended, under its light
    press; the fit is measured by a force-guarded
    :class:`~bt_insert.motion.primitives.Wiggle` and judged by
    :func:`~bt_insert.motion.fit.judge_fit`: a peg resting on the plate, on a lead-in or at
    the same depth in a larger opening or one of another shape travels on or shows more
    play along some axis than its mate allows (the longest chord of the mate's free set
    along it, :func:`~bt_insert.motion.fit.travel_limits`, the free set turned by the
    attempt's estimated grasp yaw), where a seated one meets vertical walls within its
    clearance. Sets ``inserted`` on success; the attempt records the axes probed, the
    measured and the allowed play and the verdict.
    """

    step = "verify"

    def __init__(self, name: str = "Verify Inserted") -> None:
        super().__init__(name)
        self.board = blackboard.attach(self, read=("contact_height_mm",), write=("inserted",))
        self._expected = math.nan
        self._contact = math.nan

    def make_primitive(self) -> Primitive:
        """A Wiggle, once the depth it judges from is known (a missing one fails unmoved)."""
        self._contact = float(self.board.contact_height_mm)
        self._expected = _required_insertion_depth(self.context)
        return Wiggle(self.context.config)

    def progress(self, handle: MotionHandle) -> str:
        """Feedback while wiggling."""
        return "probing the walls"

    def on_success(self, handle: MotionHandle) -> Status:
        """Judges the depth and the walls; a verdict of not inserted fails the behaviour."""
        metrics = handle.metrics
        insertion = self.context.config.insertion
        self.report_peak()
        record = self.context.attempts.running()
        # The plug's frame from the tool's: the grasp yaw the attempt allowed for.
        grasp_yaw = (
            0.0 if record is None or record.peg_yaw is None else record.peg_yaw - record.world_yaw
        )
        limits = travel_limits(
            mate_free_set(insertion.wiggle, self.context.cell.peg_free_set_mm),
            metrics.wiggle_axes_deg,
            grasp_yaw,
            insertion.wiggle.play_tolerance_mm,
        )
        fit = judge_fit(
            metrics.wiggle_fit_play_mm,
            metrics.wiggle_axes_deg,
            metrics.wiggle_free,
            limits,
            insertion.wiggle.travel_mm,
        )
        self.context.attempts.report(
            fit_axes_deg=fit.axes_deg,
            wiggle_play_mm=metrics.wiggle_play_mm,
            fit_play_mm=fit.play_mm,
            fit_max_play_mm=fit.max_play_mm,
            fit_verdict=fit.reason,
        )
        pose = self.context.cell.robot.read_pose()
        record = self.context.attempts.running()
        if record is not None and record.tool_xyz is not None:
            # Where the peg went in, against where the belief of the hole put the tool.
            entry = math.hypot(pose[0, 3] - record.tool_xyz[0], pose[1, 3] - record.tool_xyz[1])
            self.context.attempts.report(entry_offset_mm=float(entry))
        drop = uncompressed_drop(
            drop_below_contact(self._contact, float(pose[2, 3])),
            insertion.wiggle.press_force_n,
            insertion.contact_force_n,
            insertion.seat.axial_stiffness_n_per_mm,
        )
        depth_ok = is_seated(drop, self._expected, insertion.seat)
        if depth_ok and fit.fits:
            if record is not None:
                seated = peg_position(record, (float(pose[0, 3]), float(pose[1, 3])))
                self.context.attempts.report(seated_xy_mm=seated)
            reason = (
                f"seated: {drop:.2f} mm below contact (insertion depth "
                f"{self._expected:.2f} mm), {fit.reason}"
            )
            self.board.inserted = True
            self.context.attempts.close("inserted", reason)
            self.feedback_message = reason
            return Status.SUCCESS
        if not depth_ok:
            reason = (
                f"{drop:.2f} mm below the reference height, insertion depth "
                f"{self._expected:.2f} +- {insertion.seat.depth_tolerance_mm:.2f} mm"
            )
            if is_past_depth(drop, self._expected, insertion.seat):
                self.context.attempts.report(
                    wrong_opening=f"{reason}: past its seated depth, a larger opening"
                )
        else:
            reason = f"not held by its mate's walls: {fit.reason}"
            self.context.attempts.report(wrong_opening=f"at its seated depth but {fit.reason}")
        self.feedback_message = reason
        return Status.FAILURE
