"""The simulated cell's in-process CAN channel."""

from __future__ import annotations

import can
import pytest

from bt_insert.sim.lockstep_bus import LockstepBus


def frame(can_id: int, payload: bytes = b"\x01") -> can.Message:
    return can.Message(arbitration_id=can_id, data=payload, is_extended_id=False)


def test_frames_reach_the_other_ends_of_the_channel_only() -> None:
    device = can.Bus(interface="lockstep", channel="test-ends")
    host = can.Bus(interface="lockstep", channel="test-ends")
    stranger = LockstepBus("test-other-channel")
    try:
        assert isinstance(device, LockstepBus)
        sent = frame(0x01)
        device.send(sent)
        assert host.recv(timeout=0) is sent  # handed over, not copied
        assert host.recv(timeout=0) is None  # never waits
        assert device.recv(timeout=0) is None  # an end does not hear itself
        assert stranger.recv(timeout=0) is None
        # A read that may wait takes python-can's loop: the same frame, or None in the end.
        again = frame(0x01, b"\x02")
        device.send(again)
        assert host.recv(timeout=0.01) is again
        assert host.recv(timeout=0.001) is None
    finally:
        for bus in (device, host, stranger):
            bus.shutdown()


def test_filters_apply_before_recv_returns() -> None:
    device = LockstepBus("test-filters")
    host = LockstepBus(
        "test-filters", can_filters=[{"can_id": 0x02, "can_mask": 0x7FF, "extended": False}]
    )
    try:
        for can_id in (0x7F0, 0x7F1, 0x02):
            device.send(frame(can_id))
        # A non-blocking read skips the filtered frames and returns the wanted one behind.
        received = host.recv(timeout=0)
        assert received is not None and received.arbitration_id == 0x02
        assert host.recv(timeout=0) is None
    finally:
        device.shutdown()
        host.shutdown()


def test_a_closed_end_refuses_and_leaves_the_channel() -> None:
    device = LockstepBus("test-closed")
    host = LockstepBus("test-closed")
    host.shutdown()
    host.shutdown()  # idempotent
    device.send(frame(0x01))  # nobody listens any more: nothing to deliver
    with pytest.raises(can.CanOperationError, match="closed"):
        host.send(frame(0x01))
    with pytest.raises(can.CanOperationError, match="closed"):
        host.recv(timeout=0)
    device.shutdown()
