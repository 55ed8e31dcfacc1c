"""An in-process CAN channel for lockstep simulation: python-can's ``BusABC`` without copies.

python-can's ``virtual`` interface emulates a wire faithfully: every frame is deep-copied
for every receiver and passes through a locked queue, about a third of a simulated
control cycle with the F/T sensor at 1 kHz. In lockstep, sender and receiver are the
simulated sensor and the real driver in one thread, and both build a fresh
``can.Message`` for every frame, so the copy protects nothing. A :class:`LockstepBus`
hands the frame itself to the other ends of its channel.

Everything else is a bus like any other: the driver reads it through ``BusABC.recv``,
its ``can_filters`` apply (here, before ``recv`` returns, so a non-blocking read never
stops at a filtered frame with wanted ones behind it), and the frames are real
``can.Message`` objects, so the simulated cell still runs the driver's reassembly,
staleness and fault handling. It is registered with python-can as the ``lockstep``
interface (``can.Bus(interface="lockstep", channel=...)``).

A channel can be failed (:meth:`LockstepBus.set_bus_error`): until it recovers, every
send and receive on any of its ends raises ``can.CanOperationError``, as a bus-off or a
lost interface does on hardware.

Contract: a frame must not be changed after it is sent (the receiver holds the same
object). ``recv`` never waits: in lockstep a frame is either there or not yet sent.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from typing import Any

import can

_CHANNELS: dict[str, list[LockstepBus]] = {}
_CHANNEL_ERRORS: dict[str, str] = {}
_CHANNELS_LOCK = threading.Lock()
_CAN_LOG = logging.getLogger("can.bus")
"""The logger python-can's own receive loop traces every frame to (at its level 9)."""


class LockstepBus(can.BusABC):
    """One end of an in-process CAN channel.

    Args:
        channel: Channel name; ends with the same name hear each other (not themselves).
        can_filters: python-can filters applied to received frames.
        **kwargs: Accepted and ignored, as by python-can's other interfaces (``bitrate``).
    """

    def __init__(
        self,
        channel: str = "lockstep",
        can_filters: can.typechecking.CanFilters | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        self.channel_info = f"lockstep channel {channel!r}"
        self._channel = str(channel)
        self._inbox: deque[can.Message] = deque()
        self._open = True
        with _CHANNELS_LOCK:
            self._peers = _CHANNELS.setdefault(self._channel, [])
            self._peers.append(self)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Hands the frame to every other end of the channel.

        Raises:
            can.CanOperationError: If this end is shut down.
        """
        if not self._open:
            raise can.CanOperationError(f"{self.channel_info}: send on a closed bus")
        self._raise_bus_error()
        for peer in self._peers:
            if peer is not self:
                peer._inbox.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame that passes the filters, or None when none is queued.

        A non-blocking read (``timeout`` 0, the lockstep driver's every poll) takes one
        look, as python-can's loop does with no time left, without its clock reads; any
        other timeout goes through that loop.

        Args:
            timeout: Seconds to wait; 0 does not wait, None waits forever.

        Returns:
            The frame, or None.

        Raises:
            can.CanOperationError: If this end is shut down or the channel failed.
        """
        if timeout is None or timeout > 0.0:
            return super().recv(timeout)
        msg, _ = self._recv_internal(timeout)
        if msg is not None:
            _CAN_LOG.log(self.RECV_LOGGING_LEVEL, "Received: %s", msg)
        return msg

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise can.CanOperationError(f"{self.channel_info}: receive on a closed bus")
        self._raise_bus_error()
        inbox = self._inbox
        while inbox:
            msg = inbox.popleft()
            if self._matches_filters(msg):
                return msg, True
        return None, True

    def set_bus_error(self, reason: str | None) -> None:
        """Fails the whole channel, or lets it recover.

        Frames queued when the channel fails are lost, as on a bus that went off.

        Args:
            reason: What failed (it ends up in the error message); None recovers.
        """
        with _CHANNELS_LOCK:
            if reason is None:
                _CHANNEL_ERRORS.pop(self._channel, None)
                return
            _CHANNEL_ERRORS[self._channel] = reason
            for peer in self._peers:
                peer._inbox.clear()

    def _raise_bus_error(self) -> None:
        reason = _CHANNEL_ERRORS.get(self._channel)
        if reason is not None:
            raise can.CanOperationError(f"{self.channel_info}: {reason}")

    def shutdown(self) -> None:
        """Leaves the channel; frames still queued for this end are dropped."""
        if not self._open:
            return
        self._open = False
        super().shutdown()
        with _CHANNELS_LOCK:
            self._peers.remove(self)
            if not self._peers:
                _CHANNELS.pop(self._channel, None)
                _CHANNEL_ERRORS.pop(self._channel, None)
        self._inbox.clear()
