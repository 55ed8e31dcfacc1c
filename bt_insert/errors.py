"""Exception types shared across the package.

The command line maps them onto exit codes: ``InputError`` and ``ConfigError`` to 2,
``SafetyAbort`` to 3.
"""

from __future__ import annotations


class BtInsertError(Exception):
    """Base class of every error raised on purpose by bt_insert."""


class InputError(BtInsertError, ValueError):
    """Bad input from the user: a file, an image, a scene, an argument."""


class ConfigError(InputError):
    """A configuration file or value is invalid; the message names the key path."""


class DeviceError(BtInsertError, RuntimeError):
    """A device (robot, camera, force-torque sensor) failed or answered wrongly."""


class SafetyAbort(BtInsertError, RuntimeError):
    """Motion was halted by a safety rule: force limit, stale sensor data, workspace."""
