"""Admittance (stiffness) law along the tool axis: force error in, pressing speed out.

The robot is position controlled, so compliance is emulated: every cycle the force error
is turned into a speed along the pressing direction, ``v = (F_desired - F_measured) /
damping``. Positive speeds press further into the workpiece (world -z for a tool pointing
down), negative ones back off. At the equilibrium the measured force equals the desired
one, and the contact behaves like a damper of the configured damping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bt_insert.config import AdmittanceConfig
from bt_insert.errors import InputError


def admittance_speed(
    measured_force_n: float,
    desired_force_n: float,
    damping_n_s_per_mm: float,
    max_speed_mm_s: float,
) -> float:
    """Pressing speed that drives the measured contact force towards the desired one.

    Args:
        measured_force_n: Force currently pressing the tool onto the workpiece, N (>= 0 in
            contact, see :attr:`bt_insert.cell.Wrench.pressing_force`).
        desired_force_n: Force to hold, N.
        damping_n_s_per_mm: Virtual damping, N s / mm; larger is slower and softer.
        max_speed_mm_s: Bound on the returned speed in either direction, mm/s.

    Returns:
        Speed along the pressing direction in mm/s, in ``[-max_speed, +max_speed]``.

    Raises:
        InputError: If the damping or the speed bound is not positive, or a force is not
            finite.
    """
    if not damping_n_s_per_mm > 0.0:
        raise InputError(f"admittance: damping must be positive, got {damping_n_s_per_mm}")
    if not max_speed_mm_s > 0.0:
        raise InputError(f"admittance: max speed must be positive, got {max_speed_mm_s}")
    if not (math.isfinite(measured_force_n) and math.isfinite(desired_force_n)):
        raise InputError(
            f"admittance: forces must be finite, got measured={measured_force_n} "
            f"desired={desired_force_n}"
        )
    speed = (desired_force_n - measured_force_n) / damping_n_s_per_mm
    return max(-max_speed_mm_s, min(max_speed_mm_s, speed))


@dataclass(frozen=True)
class AdmittanceLaw:
    """The admittance law with its parameters bound.

    Attributes:
        desired_force_n: Force to hold, N.
        damping_n_s_per_mm: Virtual damping, N s / mm.
        max_speed_mm_s: Speed bound, mm/s.
    """

    desired_force_n: float
    damping_n_s_per_mm: float
    max_speed_mm_s: float

    def __post_init__(self) -> None:
        # Validate once here so a bad law fails at construction, not in the control cycle.
        admittance_speed(0.0, self.desired_force_n, self.damping_n_s_per_mm, self.max_speed_mm_s)

    @classmethod
    def from_config(cls, config: AdmittanceConfig, desired_force_n: float) -> AdmittanceLaw:
        """Builds the law from ``motion.admittance``.

        Args:
            config: The admittance section.
            desired_force_n: Force to hold, N.

        Returns:
            The law.
        """
        return cls(desired_force_n, config.damping_n_s_per_mm, config.max_speed_mm_s)

    def speed(self, measured_force_n: float) -> float:
        """Pressing speed for a measured force.

        Args:
            measured_force_n: Pressing force, N.

        Returns:
            Speed along the pressing direction, mm/s.
        """
        return admittance_speed(
            measured_force_n, self.desired_force_n, self.damping_n_s_per_mm, self.max_speed_mm_s
        )
