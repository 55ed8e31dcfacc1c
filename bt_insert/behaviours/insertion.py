"""Insertion behaviours: retract, approach, contact, spiral search and verification.

Each attempt appends an :class:`~bt_insert.records.AttemptRecord` (in Approach) and the
later steps fill it in, so the runner can report every attempt with its hole and yaw.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from py_trees.common import Status

from bt_insert import blackboard
from bt_insert.behaviours.base import ContextBehaviour, MotionBehaviour
from bt_insert.errors import InputError
from bt_insert.geometry import tool_down_pose, tool_yaw, wrap_angle
from bt_insert.motion.primitives import GuardedDescend, MoveTo, SpiralSearch
from bt_insert.motion.primitives import Retract as RetractPrimitive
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


class Retract(MotionBehaviour):
    """Backs the tool straight up to the safe height above the plate before an attempt."""

    def __init__(self, name: str = "Retract") -> None:
        super().__init__(name)
        self.board = blackboard.attach(self, read=("candidates",))

    def make_primitive(self) -> Any:
        """A Retract to ``retract_height_mm`` above the highest candidate (or stays higher)."""
        config = self.context.config
        plate_z = max(float(c.centroid_world[2]) for c in self.board.candidates)
        current_z = float(self.context.cell.robot.read_pose()[2, 3])
        target_z = max(current_z, plate_z + config.insertion.retract_height_mm)
        return RetractPrimitive(target_z, config, absolute=True)


class Approach(MotionBehaviour):
    """Moves to ``approach_height_mm`` above a hole at one yaw hypothesis.

    Args:
        hole_rank: Rank of the hole (0 = best).
        yaw_rank: Rank of the yaw hypothesis for that hole (0 = best).
        name: Behaviour name.
    """

    def __init__(self, hole_rank: int, yaw_rank: int, name: str | None = None) -> None:
        super().__init__(name or f"Approach {hole_rank + 1} {yaw_rank + 1}")
        self.hole_rank = hole_rank
        self.yaw_rank = yaw_rank
        self.board = blackboard.attach(
            self,
            read=("hole_ranking", "candidates", "yaw_hypotheses", "attempts"),
            write=("attempts",),
        )

    def make_primitive(self) -> Any:
        """A MoveTo above the hole at the hypothesis' yaw; records the attempt."""
        hypotheses = self.board.yaw_hypotheses.get(self.hole_rank, [])
        if self.yaw_rank >= len(hypotheses):
            raise InputError(
                f"no yaw hypothesis {self.yaw_rank + 1} for hole rank {self.hole_rank + 1}"
            )
        index = self.board.hole_ranking[self.hole_rank]
        x, y, z = (float(v) for v in self.board.candidates[index].centroid_world)
        config, robot, clock = self.context.config, self.context.cell.robot, self.context.cell.clock
        yaw = nearest_equivalent_yaw(
            hypotheses[self.yaw_rank].world_yaw, tool_yaw(robot.read_pose())
        )
        attempts = list(self.board.attempts) if self.board.exists("attempts") else []
        attempts.append(
            AttemptRecord(
                hole_rank=self.hole_rank,
                hole_index=index,
                yaw_rank=self.yaw_rank,
                world_yaw=wrap_angle(yaw),
                target_xyz=(x, y, z),
                started_s=clock.now(),
            )
        )
        self.board.attempts = attempts
        pose = tool_down_pose(x, y, z + config.insertion.approach_height_mm, yaw)
        self.feedback_message = f"to hole {index} at {math.degrees(wrap_angle(yaw)):.1f} deg"
        return MoveTo(pose, config)

    def on_failure(self, reason: str) -> None:
        """Marks the attempt failed at the approach."""
        _close_attempt(self, "approach", reason)


def _current_attempt(behaviour: Any) -> AttemptRecord | None:
    if not behaviour.board.exists("attempts") or not behaviour.board.attempts:
        return None
    record: AttemptRecord = behaviour.board.attempts[-1]
    return record


def _close_attempt(behaviour: Any, outcome: str, reason: str) -> None:
    record = _current_attempt(behaviour)
    if record is not None and record.outcome == "running":
        record.outcome = outcome
        record.reason = reason
        record.ended_s = behaviour.context.cell.clock.now()


class Contact(MotionBehaviour):
    """Lowers under the stiffness law until the contact force is reached."""

    def __init__(self, name: str = "Contact") -> None:
        super().__init__(name)
        self.board = blackboard.attach(
            self, read=("attempts",), write=("contact_height_mm", "attempts")
        )

    def make_primitive(self) -> Any:
        """A GuardedDescend that knows the estimated plate height at the hole.

        A well-aimed peg enters the hole without touching the plate; the expected surface
        lets the descent end (as contact at the plate height) instead of failing.
        """
        record = _current_attempt(self)
        surface = None if record is None else float(record.target_xyz[2])
        return GuardedDescend(self.context.config, expected_surface_z_mm=surface)

    def progress(self) -> str:
        """Feedback while descending."""
        return f"descending, peak {self.handle.metrics.peak_force_n:.2f} N"

    def on_success(self) -> Status:
        """Stores the contact height."""
        height = float(self.handle.metrics.contact_height_mm)
        self.board.contact_height_mm = height
        record = _current_attempt(self)
        if record is not None:
            record.contact_height_mm = height
        self.feedback_message = f"z={height:.2f} mm: {self.handle.reason}"
        return Status.SUCCESS

    def on_failure(self, reason: str) -> None:
        """Marks the attempt failed at contact (or safety)."""
        _close_attempt(self, "safety" if self._is_safety() else "contact", reason)

    def _is_safety(self) -> bool:
        return bool(self.handle is not None and self.handle.safety)


class Spiral(MotionBehaviour):
    """Archimedean spiral search in light contact until the peg drops in."""

    def __init__(self, name: str = "Spiral") -> None:
        super().__init__(name)
        self.board = blackboard.attach(
            self, read=("contact_height_mm", "attempts"), write=("attempts",)
        )

    def make_primitive(self) -> Any:
        """A SpiralSearch from the contact height."""
        return SpiralSearch(float(self.board.contact_height_mm), self.context.config)

    def progress(self) -> str:
        """Feedback while searching."""
        metrics = self.handle.metrics
        return f"r={metrics.spiral_radius_mm:.2f} mm, {metrics.spiral_turns:.1f} turns"

    def _record_metrics(self) -> None:
        record = _current_attempt(self)
        if record is not None and self.handle is not None:
            record.spiral_radius_mm = float(self.handle.metrics.spiral_radius_mm)
            record.spiral_turns = float(self.handle.metrics.spiral_turns)

    def on_success(self) -> Status:
        """Records how far the spiral went."""
        self._record_metrics()
        self.feedback_message = f"dropped in after {self.handle.metrics.spiral_turns:.2f} turns"
        return Status.SUCCESS

    def on_failure(self, reason: str) -> None:
        """Marks the attempt failed in the spiral (or safety)."""
        self._record_metrics()
        safety = self.handle is not None and self.handle.safety
        _close_attempt(self, "safety" if safety else "spiral", reason)


class VerifyInserted(ContextBehaviour):
    """Checks the tool sits below the contact height by the insertion depth."""

    def __init__(self, name: str = "Verify Inserted") -> None:
        super().__init__(name)
        self.board = blackboard.attach(
            self, read=("contact_height_mm", "attempts"), write=("inserted", "attempts")
        )

    def update(self) -> Status:
        """Compares the measured tool height with the contact height."""
        insertion = self.context.config.insertion
        z = float(self.context.cell.robot.read_pose()[2, 3])
        drop = float(self.board.contact_height_mm) - z
        # A small allowance: the admittance law settles the peg a little above the target depth.
        if drop >= 0.9 * insertion.insertion_depth_mm and np.isfinite(drop):
            self.board.inserted = True
            _close_attempt(self, "inserted", f"{drop:.2f} mm below contact")
            self.feedback_message = f"inserted: {drop:.2f} mm below contact"
            return Status.SUCCESS
        reason = f"only {drop:.2f} mm below contact, need {insertion.insertion_depth_mm:.2f}"
        _close_attempt(self, "verify", reason)
        self.feedback_message = reason
        return Status.FAILURE
