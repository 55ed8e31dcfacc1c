"""A loopback MELFA controller: UDP on 127.0.0.1 speaking MXTCMD.

The tests drive the real MELFA driver against it, and the simulated cell puts its arm
behind it (``sim.robot_link: melfa``) so the fault campaign reaches the driver's link
handling.

Every move command is handed to an arm. A reply carries the last commanded pose in the
commanded-pose slot and the arm's pose in the encoder-pose slot. The default arm tracks
its setpoints exactly, so the emulated pose is the integral of the commanded steps; the
simulated cell's arm can be plugged in instead (it moves at its next cycle, so the encoder
pose lags the command by one cycle, as a real arm lags its setpoints). An arm
that refuses a setpoint puts the emulator into an alarm: it stops answering, as a
controller in error does. Faults are injected per CCount with :meth:`MelfaEmulator.inject`,
or drawn for every command by a ``fault_source``.
"""

from __future__ import annotations

import enum
import socket
import threading
from collections.abc import Callable
from dataclasses import replace
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from bt_insert.drivers.melfa_protocol import (
    Command,
    DataType,
    MxtPacket,
    PacketError,
    PoseData,
)
from bt_insert.errors import DeviceError
from bt_insert.geometry import transform_from_xyzabc, xyzabc_from_transform

# Right-handed, above, non-flip arm configuration, so copying the flags is observable.
DEFAULT_SFLG1 = 7
DEFAULT_SFLG2 = 0x00100000
DEFAULT_START = (350.0, 0.0, 450.0, float(np.pi), 0.0, 0.0)


class Fault(enum.Enum):
    """What goes wrong with the reply to one command."""

    LOST = "no reply at all"
    LATE = "reply held back until the next command arrives, then sent before that reply"
    SHORT = "a truncated datagram before the proper reply"
    WRONG_COUNTER = "a reply carrying another CCount before the proper reply"
    SHORT_ONLY = "only a truncated datagram, no proper reply"
    GARBAGE = "instead of the reply, one with the right CCount but random bytes as its poses"
    DROPPED_POSE = "instead of the reply, one with the right CCount whose poses are 30 mm lower"


class Arm(Protocol):
    """What the emulator drives: the pose in the robot base frame and a setpoint input."""

    def read_pose(self) -> NDArray[np.float64]:
        """Current ``T_base_tool``."""
        ...

    def command(self, T_base_tool: NDArray[np.float64]) -> None:
        """Takes the setpoint of this cycle; raises DeviceError to refuse it."""
        ...


class TrackingArm:
    """An arm whose pose is its last setpoint.

    Args:
        xyzabc: Initial pose (mm, rad).
    """

    def __init__(self, xyzabc: tuple[float, float, float, float, float, float]) -> None:
        self._pose = transform_from_xyzabc(xyzabc)

    def read_pose(self) -> NDArray[np.float64]:
        """The last setpoint."""
        return self._pose.copy()

    def command(self, T_base_tool: NDArray[np.float64]) -> None:
        """Moves there at once."""
        self._pose = np.array(T_base_tool, dtype=float)


class MelfaEmulator:
    """Controller emulator; use as a context manager or call :meth:`start`/:meth:`stop`.

    Args:
        xyzabc: Initial pose of the default arm (mm, rad).
        arm: Arm to drive instead of a :class:`TrackingArm` at ``xyzabc``.
        sflg1: Structural flag 1 reported with every pose.
        sflg2: Structural flag 2.
        fault_source: Called with the CCount of every command without an injected fault;
            returns the fault of its reply, or None.
    """

    def __init__(
        self,
        xyzabc: tuple[float, float, float, float, float, float] = DEFAULT_START,
        arm: Arm | None = None,
        sflg1: int = DEFAULT_SFLG1,
        sflg2: int = DEFAULT_SFLG2,
        fault_source: Callable[[int], Fault | None] | None = None,
    ) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.settimeout(0.05)
        self._arm: Arm = arm if arm is not None else TrackingArm(xyzabc)
        self._commanded = self._arm.read_pose()
        self._flags = (sflg1, sflg2)
        self._faults: dict[int, Fault] = {}
        self._fault_source = fault_source
        self._held: bytes | None = None
        self._lock = threading.Lock()
        self._running = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="melfa-emulator", daemon=True)
        self.received: list[MxtPacket] = []
        self.ended = threading.Event()
        self.alarm: str | None = None

    @property
    def port(self) -> int:
        """UDP port the emulator listens on."""
        return int(self._sock.getsockname()[1])

    @property
    def pose(self) -> NDArray[np.float64]:
        """Current pose vector [x, y, z, a, b, c] of the arm."""
        with self._lock:
            return xyzabc_from_transform(self._arm.read_pose())

    def moves(self) -> list[MxtPacket]:
        """Move commands received so far."""
        with self._lock:
            return [packet for packet in self.received if packet.command == Command.MOVE]

    def inject(self, counter: int, fault: Fault) -> None:
        """Makes the reply to the command with this CCount go wrong.

        Args:
            counter: CCount of the command (the handshake is 0, the first move 1).
            fault: What happens.
        """
        with self._lock:
            self._faults[counter] = fault

    def start(self) -> MelfaEmulator:
        """Starts serving in a background thread.

        Returns:
            self.
        """
        self._running.set()
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stops serving and closes the socket."""
        self._running.clear()
        self._thread.join(timeout=2.0)
        self._sock.close()

    def __enter__(self) -> MelfaEmulator:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def _serve(self) -> None:
        while self._running.is_set():
            try:
                payload, address = self._sock.recvfrom(1024)
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                packet = MxtPacket.unpack(payload)
            except PacketError:
                continue  # A real controller ignores what it cannot parse.
            for datagram in self._answer(packet):
                self._sock.sendto(datagram, address)

    def _answer(self, packet: MxtPacket) -> list[bytes]:
        with self._lock:
            self.received.append(packet)
            if packet.command == Command.END:
                self.ended.set()
                return []
            if self.alarm is not None:
                return []
            if packet.command == Command.MOVE and packet.send_type == DataType.POSE:
                commanded = transform_from_xyzabc(PoseData.unpack(packet.data[0]).xyzabc)
                try:
                    self._arm.command(commanded)
                except DeviceError as error:
                    self.alarm = str(error)
                    return []
                self._commanded = commanded
            reply = self._reply(packet)
            fault = self._faults.pop(packet.c_count, None)
            if fault is None and self._fault_source is not None and packet.command == Command.MOVE:
                fault = self._fault_source(packet.c_count)
            held, self._held = self._held, None
        out = [held] if held is not None else []
        if fault is Fault.LOST:
            return out
        if fault is Fault.LATE:
            with self._lock:
                self._held = reply
            return out
        if fault in (Fault.SHORT, Fault.SHORT_ONLY):
            out.append(reply[:100])
            if fault is Fault.SHORT_ONLY:
                return out
        if fault is Fault.WRONG_COUNTER:
            wrong = MxtPacket.unpack(reply)
            out.append(replace(wrong, c_count=wrong.c_count + 1000).pack())
        if fault in (Fault.GARBAGE, Fault.DROPPED_POSE):
            out.append(self._corrupt(MxtPacket.unpack(reply), fault))
            return out
        out.append(reply)
        return out

    def _corrupt(self, reply: MxtPacket, fault: Fault) -> bytes:
        rng = np.random.default_rng(reply.c_count)
        blocks = []
        for slot_type, block in zip(reply.recv_types, reply.data, strict=True):
            if slot_type not in (DataType.POSE, DataType.ENCODER_POSE):
                blocks.append(block)
            elif fault is Fault.GARBAGE:
                blocks.append(rng.bytes(len(block)))
            else:
                pose = PoseData.unpack(block)
                xyzabc = list(pose.xyzabc)
                xyzabc[2] -= 30.0
                blocks.append(replace(pose, xyzabc=tuple(xyzabc)).pack())
        return replace(reply, data=(blocks[0], blocks[1], blocks[2], blocks[3])).pack()

    def _pose_block(self, T_base_tool: NDArray[np.float64]) -> bytes:
        x, y, z, a, b, c = (float(v) for v in xyzabc_from_transform(T_base_tool))
        return PoseData((x, y, z, a, b, c), 0.0, 0.0, *self._flags).pack()

    def _reply(self, packet: MxtPacket) -> bytes:
        blocks = {
            DataType.POSE: self._pose_block(self._commanded),
            DataType.ENCODER_POSE: self._pose_block(self._arm.read_pose()),
        }
        data = tuple(blocks.get(DataType(t), bytes(40)) for t in packet.recv_types)
        return MxtPacket(
            command=packet.command,
            send_type=packet.send_type,
            recv_types=packet.recv_types,
            data=(data[0], data[1], data[2], data[3]),
            c_count=packet.c_count,
        ).pack()
