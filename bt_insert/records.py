"""Plain records the behaviours exchange on the blackboard and the runner reports."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from bt_insert.belief import BeliefEstimate


@dataclass(frozen=True)
class YawHypothesis:
    """One candidate yaw for inserting the peg into a hole.

    Attributes:
        rotation_deg: Rotation of the canonical crop (0, 90, 180 or 270 with the ``rect4``
            candidates, multiples of 30 with ``fine``).
        image_angle_deg: Angle in the image, theta + rotation (+ the scorer's residual
            angle with ``fine`` candidates), counter-clockwise on screen.
        world_yaw: Tool yaw in the world frame that aligns the peg, radians.
        yes: The scorer's answer for this rotation.
        probability: Its probability.
    """

    rotation_deg: int
    image_angle_deg: float
    world_yaw: float
    yes: bool
    probability: float


@dataclass(frozen=True)
class AttemptRecord:
    """What happened in one insertion attempt.

    Records are immutable: the context's :class:`~bt_insert.behaviours.attempts.AttemptLog`
    replaces the current one as the steps of the attempt report into it.

    Attributes:
        hole_rank: Rank of the hole in the hole ranking (0 = best).
        hole_index: Index of the candidate among the detections.
        yaw_rank: Rank of the yaw hypothesis (0 = best).
        world_yaw: Commanded tool yaw, radians.
        target_xyz: Hole position used for the approach, mm.
        peg_yaw: World yaw the peg should have: the yaw hypothesis, radians.
        tool_xyz: Commanded tool position above the hole at the approach height, mm: the
            hole position moved by the in-hand correction.
        in_hand_corrected: Whether the approach corrected for an in-hand estimate.
        outcome: ``running``, ``inserted`` or the failing step (``approach``, ``contact``,
            ``spiral``, ``seat``, ``verify``, ``safety``).
        reason: Human-readable reason of the outcome.
        contact_height_mm: Height where contact was made, if it was.
        spiral_radius_mm: Radius reached by the spiral search.
        spiral_turns: Turns reached by the spiral search.
        seat_depth_mm: Drop below the contact height the seating push reached.
        seating_force_n: Largest pressing force before the peg reached its insertion
            depth: what seating it took.
        reseats: Re-seats made after the seat push stopped short (lift, re-centre, wiggle
            and push again).
        reseat_freed: Whether a re-seat pushed the plug to its insertion depth; None when
            none was made.
        peak_force_n: Largest force magnitude read during the attempt.
        fit_axes_deg: The axes the fit probe pushed along, degrees from the tool's x axis.
        wiggle_play_mm: Play between the walls along each of them, as the tool moved (the
            wrist's compliance included).
        fit_play_mm: The same with the compliance taken out: the clearance measured.
        fit_max_play_mm: The largest play a mate allows along each (the longest chord of
            its free set along the axis plus the tolerance).
        fit_verdict: What the lateral probe concluded (held by walls, too loose, free).
        entry_offset_mm: How far from the approach's tool position the tool stood when the
            peg was verified: the offset of the opening it entered from the hole's belief.
        belief_before: The hole's believed position when the attempt began (it aimed at
            the mean).
        belief_after: The same once the attempt's evidence was taken in.
        search_radius_mm: Radius the attempt's spiral was sized to.
        spiral_centre_xy_mm: Tool xy the spiral was centred on.
        pause_xy_mm: Tool xy where the spiral paused (lead-ins, walls).
        entry_xy_mm: Tool xy where the peg entered an opening, if it did.
        reference_height_mm: The height the attempt's depths were measured from.
        reference_source: Where it came from
            (:data:`~bt_insert.motion.depth.ReferenceSource`).
        rim_height_mm: The plate height at the hole's rim the attempt felt, if it did.
        seated_xy_mm: Where the peg tip was when the insertion was verified, world mm:
            where the hole really is (the cell's corrections learn from it).
        wrong_opening: Why the opening the peg entered is not its mate (past its seated
            depth, looser than the mate), None otherwise: it demotes the hole.
        started_s: Clock time when the attempt began.
        ended_s: Clock time when it ended.
    """

    hole_rank: int
    hole_index: int
    yaw_rank: int
    world_yaw: float
    target_xyz: tuple[float, float, float]
    peg_yaw: float | None = None
    tool_xyz: tuple[float, float, float] | None = None
    in_hand_corrected: bool = False
    outcome: str = "running"
    reason: str = ""
    contact_height_mm: float | None = None
    spiral_radius_mm: float | None = None
    spiral_turns: float | None = None
    seat_depth_mm: float | None = None
    seating_force_n: float | None = None
    reseats: int = 0
    reseat_freed: bool | None = None
    peak_force_n: float = 0.0
    fit_axes_deg: tuple[float, ...] | None = None
    wiggle_play_mm: tuple[float | None, ...] | None = None
    fit_play_mm: tuple[float | None, ...] | None = None
    fit_max_play_mm: tuple[float, ...] | None = None
    fit_verdict: str | None = None
    entry_offset_mm: float | None = None
    belief_before: BeliefEstimate | None = None
    belief_after: BeliefEstimate | None = None
    search_radius_mm: float | None = None
    spiral_centre_xy_mm: tuple[float, float] | None = None
    pause_xy_mm: tuple[tuple[float, float], ...] = ()
    entry_xy_mm: tuple[float, float] | None = None
    reference_height_mm: float | None = None
    reference_source: str | None = None
    rim_height_mm: float | None = None
    seated_xy_mm: tuple[float, float] | None = None
    wrong_opening: str | None = None
    started_s: float = 0.0
    ended_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary of the record."""
        return asdict(self)


@dataclass(frozen=True)
class BehaviourError:
    """An exception a behaviour raised, which ended it in FAILURE instead of the tree.

    Attributes:
        behaviour: Name of the behaviour.
        exception: Class name of the exception.
        message: The exception's message.
        location: Where it was raised (``file.py:line in function``).
        time_s: Clock time when the behaviour failed; None without a context.
        device_fault: True for a :class:`~bt_insert.errors.DeviceError`: the episode ends
            as a device fault (exit code 3), not as "not inserted".
    """

    behaviour: str
    exception: str
    message: str
    location: str
    time_s: float | None
    device_fault: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary of the record."""
        return asdict(self)


@dataclass(frozen=True)
class InHandEstimate:
    """The peg's pose in the gripper, as perception measured it from a peg view.

    Coordinates are the tool's yaw frame: world axes turned by the tool yaw, for a tool
    pointing down (x along the tool x axis, z up, y completing the frame), origin at the
    tool centre point.

    Attributes:
        offset_mm: Centre of the peg tip's silhouette.
        yaw_rad: Peg yaw minus tool yaw: how far the peg's outline axes are turned from
            the tool axes, in (-pi/4, pi/4].
        yaw_measured: False when the silhouette has no principal axis (round, square):
            ``yaw_rad`` is then 0 and no yaw is corrected.
        pixels: Silhouette pixels measured.
    """

    offset_mm: tuple[float, float]
    yaw_rad: float
    yaw_measured: bool
    pixels: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary of the estimate."""
        return asdict(self)


@dataclass(frozen=True)
class EpisodeBelief:
    """What the executive believed at the end of an episode, for a simulator's ground
    truth to compare with (:class:`bt_insert.cell.GroundTruth`).

    Attributes:
        attempts: Every attempt, in order.
        hole_centres: World centroid of every detected candidate, detection order.
        in_hand: The in-hand estimate, None when none was made.
    """

    attempts: tuple[AttemptRecord, ...]
    hole_centres: tuple[tuple[float, float, float], ...]
    in_hand: InHandEstimate | None
