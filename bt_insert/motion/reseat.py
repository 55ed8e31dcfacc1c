"""The maths of a re-seat: where to lift to, how far to re-centre, the wiggle's path.

A plug that stops short of its insertion depth in an opening is usually held by what the
wrist presses it into: its face on a tongue or pin, or the walls' friction, which grows
with the lateral preload the wrist puts on a plug the walls hold off the setpoint, and
with the wedging of a tilted plug. Whitney's quasi-static analysis of compliantly held
pegs (D. E. Whitney, "Quasi-Static Assembly of Compliantly Supported Rigid Parts", ASME
J. Dyn. Sys., Meas., Control 104(1), 1982) gives both: the friction grows with the
contact forces the compliance builds up, and the wedge with the lateral and angular
misalignment. A re-seat takes them out: it relieves the press and lifts the plug slightly,
moves the setpoint onto the plug by the wrist's measured deflection (the lateral force
over the wrist's lateral stiffness), and pushes again while drawing a small figure eight,
so that a plug still misaligned within its clearance is swept across it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from bt_insert.config import InsertionConfig
from bt_insert.errors import InputError
from bt_insert.geometry import FloatArray


def recentre_step(
    lateral_force_n: ArrayLike, stiffness_n_per_mm: float, max_force_n: float
) -> FloatArray:
    """The setpoint shift that takes the wrist's lateral deflection out.

    The environment's lateral force on the tool is the wrist's spring, stretched between the
    setpoint and the plug the walls hold: ``F = k (x_plug - x_setpoint)``, so the plug lies
    ``F / k`` from the setpoint, along the force.

    Args:
        lateral_force_n: World x and y of the environment's force on the tool, N.
        stiffness_n_per_mm: The wrist's lateral stiffness, N/mm.
        max_force_n: Largest force taken as the wrist's deflection: a stronger one is clipped
            to it along its direction (a peg that entered an opening was never pressed
            harder sideways than the spiral allows).

    Returns:
        World x and y of the shift, mm.

    Raises:
        InputError: If the stiffness or the bound is not positive, or the force not finite.
    """
    force = np.asarray(lateral_force_n, dtype=float).reshape(2)
    if not (stiffness_n_per_mm > 0.0 and max_force_n > 0.0):
        raise InputError(
            f"re-centring: stiffness ({stiffness_n_per_mm}) and force bound ({max_force_n}) "
            "must be positive"
        )
    if not np.all(np.isfinite(force)):
        raise InputError(f"re-centring: lateral force must be finite, got {force.tolist()}")
    magnitude = float(np.hypot(force[0], force[1]))
    if magnitude > max_force_n:
        force = force * (max_force_n / magnitude)
    return force / stiffness_n_per_mm


def figure_eight(
    elapsed_s: float, amplitude_mm: float, speed_mm_s: float
) -> tuple[FloatArray, FloatArray]:
    """The wiggle's offset from its centre and its rate: a figure eight through the centre.

    ``x = a sin(w t)``, ``y = a sin(2 w t)``: it starts at the centre (no jump from where the
    push begins), crosses it twice per turn and reaches ``a`` along each axis, so a plug
    free within its clearance is swept across it both ways. Its speed is highest at the
    centre, ``a w sqrt(5)``; ``w`` is chosen to make that ``speed_mm_s``.

    Args:
        elapsed_s: Time since the wiggle began, s.
        amplitude_mm: Largest offset along each axis, mm (0: no wiggle).
        speed_mm_s: Top speed along the path, mm/s.

    Returns:
        The x, y offset in mm and its rate in mm/s.

    Raises:
        InputError: If the speed is not positive, the amplitude negative, or an input not
            finite.
    """
    if not (
        math.isfinite(elapsed_s) and 0.0 <= amplitude_mm < math.inf and 0.0 < speed_mm_s < math.inf
    ):
        raise InputError(
            f"wiggle: time ({elapsed_s}) must be finite, the amplitude ({amplitude_mm}) "
            f"finite and >= 0, the speed ({speed_mm_s}) positive"
        )
    if amplitude_mm == 0.0:
        return np.zeros(2), np.zeros(2)
    omega = speed_mm_s / (amplitude_mm * math.sqrt(5.0))
    phase = omega * elapsed_s
    offset = amplitude_mm * np.array([math.sin(phase), math.sin(2.0 * phase)])
    rate = amplitude_mm * omega * np.array([math.cos(phase), 2.0 * math.cos(2.0 * phase)])
    return offset, rate


def lift_ceiling(contact_height_mm: float, insertion: InsertionConfig) -> float:
    """The highest the re-seat's lift may take the tool.

    An entered plug is at least ``insertion_depth_mm`` below the contact height; lifted by
    at most ``seat.reseat_lift_mm`` (which the configuration keeps below that depth) above
    that, it stays inside the opening whatever the wrist's axial compression was.

    Args:
        contact_height_mm: World z of the tool at contact (the depth reference).
        insertion: The insertion section.

    Returns:
        World z in mm.
    """
    return contact_height_mm - insertion.insertion_depth_mm + insertion.seat.reseat_lift_mm
