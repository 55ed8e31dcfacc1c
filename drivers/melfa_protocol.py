"""The MXTCMD packet of MELFA real-time external control, packed and unpacked.

One packet layout serves both directions (PC -> controller command, controller -> PC
reply). It is 196 bytes, little-endian::

    u16 Command   u16 SendType   u16 RecvType   u16 reserve
    40-byte data            (command data typed by SendType; in a reply, monitor data
                             typed by RecvType)
    u16 SendIOType  u16 RecvIOType  u16 BitTop  u16 BitMask  u16 IoData  u16 TCount
    u32 CCount
    3 x (u16 RecvTypeN, u16 reserveN, 40-byte dataN)   (further monitor data)

A 40-byte data block holds a pose (x y z mm, a b c rad, l1 l2 as f32, then u32 sflg1,
sflg2), a joint vector (8 f32 rad, 8 unused bytes) or motor pulses (8 i32, 8 unused bytes).

Everything here is pure: no sockets, so the driver and the test emulator share it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from enum import IntEnum

from bt_insert.errors import DeviceError

PACKET_SIZE = 196
DATA_SIZE = 40
MONITOR_SLOTS = 4

_PACKET = struct.Struct("<4H40s6HI" + "2H40s" * (MONITOR_SLOTS - 1))
_POSE = struct.Struct("<8f2I")
_JOINT = struct.Struct("<8f8x")
_PULSE = struct.Struct("<8i8x")
_EMPTY = bytes(DATA_SIZE)


class Command(IntEnum):
    """Value of the ``Command`` field."""

    NULL = 0
    MOVE = 1
    END = 255


class DataType(IntEnum):
    """Value of ``SendType`` and the ``RecvType`` fields."""

    NULL = 0
    POSE = 1
    JOINT = 2
    PULSE = 3
    FILTERED_POSE = 4
    FILTERED_JOINT = 5
    FILTERED_PULSE = 6
    ENCODER_POSE = 7
    ENCODER_JOINT = 8
    ENCODER_PULSE = 9
    CURRENT_COMMAND = 10
    CURRENT_FEEDBACK = 11


POSE_TYPES = frozenset({DataType.POSE, DataType.FILTERED_POSE, DataType.ENCODER_POSE})


class PacketError(DeviceError):
    """A packet that does not follow the MXTCMD layout."""


@dataclass(frozen=True)
class PoseData:
    """The pose variant of a data block.

    Attributes:
        xyzabc: x, y, z in mm and a, b, c in rad (MELFA fixed-axis XYZ angles).
        l1: Additional axis 1 (mm or rad).
        l2: Additional axis 2.
        sflg1: Structural flag 1 (arm configuration), copied from the controller's pose.
        sflg2: Structural flag 2 (multi-turn information).
    """

    xyzabc: tuple[float, float, float, float, float, float]
    l1: float = 0.0
    l2: float = 0.0
    sflg1: int = 0
    sflg2: int = 0

    def pack(self) -> bytes:
        """Encodes the pose as a 40-byte data block.

        Returns:
            The block.
        """
        return _POSE.pack(*self.xyzabc, self.l1, self.l2, self.sflg1, self.sflg2)

    @classmethod
    def unpack(cls, block: bytes) -> PoseData:
        """Decodes a 40-byte data block as a pose.

        Args:
            block: The data block.

        Returns:
            The pose.
        """
        x, y, z, a, b, c, l1, l2, sflg1, sflg2 = _POSE.unpack(block)
        return cls((x, y, z, a, b, c), l1, l2, sflg1, sflg2)


def pack_joints(joints: tuple[float, ...]) -> bytes:
    """Encodes up to eight joint angles (rad) as a data block, unused axes zero.

    Args:
        joints: Joint angles J1... in radians.

    Returns:
        The 40-byte block.

    Raises:
        ValueError: If more than eight values are given.
    """
    if len(joints) > 8:
        raise ValueError(f"at most 8 joint values fit a data block, got {len(joints)}")
    return _JOINT.pack(*joints, *([0.0] * (8 - len(joints))))


def unpack_joints(block: bytes) -> tuple[float, ...]:
    """Decodes a data block as eight joint angles in radians.

    Args:
        block: The 40-byte block.

    Returns:
        Eight angles.
    """
    return tuple(_JOINT.unpack(block))


def pack_pulses(pulses: tuple[int, ...]) -> bytes:
    """Encodes up to eight motor pulse counts as a data block.

    Args:
        pulses: Pulse counts J1...

    Returns:
        The 40-byte block.

    Raises:
        ValueError: If more than eight values are given.
    """
    if len(pulses) > 8:
        raise ValueError(f"at most 8 pulse values fit a data block, got {len(pulses)}")
    return _PULSE.pack(*pulses, *([0] * (8 - len(pulses))))


def unpack_pulses(block: bytes) -> tuple[int, ...]:
    """Decodes a data block as eight motor pulse counts.

    Args:
        block: The 40-byte block.

    Returns:
        Eight counts.
    """
    return tuple(_PULSE.unpack(block))


def _empty_blocks() -> tuple[bytes, bytes, bytes, bytes]:
    return (_EMPTY, _EMPTY, _EMPTY, _EMPTY)


@dataclass(frozen=True)
class MxtPacket:
    """One MXTCMD packet.

    Slot 0 of ``recv_types``/``data`` is the ``RecvType``/``dat`` pair, slots 1-3 are
    ``RecvType1..3``/``dat1..3``. In a command, ``data[0]`` carries the command (typed by
    ``send_type``) while ``recv_types`` ask for the monitor data of the reply.

    Attributes:
        command: ``Command`` field (see :class:`Command`).
        send_type: ``SendType`` field (see :class:`DataType`).
        recv_types: The four ``RecvType`` fields.
        data: The four 40-byte data blocks.
        send_io_type: ``SendIOType``.
        recv_io_type: ``RecvIOType``.
        bit_top: ``BitTop``.
        bit_mask: ``BitMask``.
        io_data: ``IoData``.
        t_count: ``TCount``: cycles the controller went without a command.
        c_count: ``CCount``: the communication counter.
    """

    command: int = Command.NULL
    send_type: int = DataType.NULL
    recv_types: tuple[int, int, int, int] = (DataType.NULL,) * 4
    data: tuple[bytes, bytes, bytes, bytes] = field(default_factory=_empty_blocks)
    send_io_type: int = 0
    recv_io_type: int = 0
    bit_top: int = 0
    bit_mask: int = 0
    io_data: int = 0
    t_count: int = 0
    c_count: int = 0

    def pack(self) -> bytes:
        """Encodes the packet.

        Returns:
            Exactly :data:`PACKET_SIZE` bytes.

        Raises:
            PacketError: If a field does not fit its width or a block is not 40 bytes.
        """
        if len(self.recv_types) != MONITOR_SLOTS or len(self.data) != MONITOR_SLOTS:
            raise PacketError(f"an MXTCMD packet has {MONITOR_SLOTS} monitor slots")
        if any(len(block) != DATA_SIZE for block in self.data):
            raise PacketError(f"every MXTCMD data block must be {DATA_SIZE} bytes")
        monitors: list[int | bytes] = []
        for slot in range(1, MONITOR_SLOTS):
            monitors += [self.recv_types[slot], 0, self.data[slot]]
        try:
            return _PACKET.pack(
                self.command,
                self.send_type,
                self.recv_types[0],
                0,
                self.data[0],
                self.send_io_type,
                self.recv_io_type,
                self.bit_top,
                self.bit_mask,
                self.io_data,
                self.t_count,
                self.c_count,
                *monitors,
            )
        except struct.error as error:
            raise PacketError(f"MXTCMD field out of range: {error}") from None

    @classmethod
    def unpack(cls, payload: bytes) -> MxtPacket:
        """Decodes a received datagram.

        Args:
            payload: The datagram.

        Returns:
            The packet.

        Raises:
            PacketError: If the datagram is not exactly :data:`PACKET_SIZE` bytes.
        """
        if len(payload) != PACKET_SIZE:
            raise PacketError(f"MXTCMD packet must be {PACKET_SIZE} bytes, got {len(payload)}")
        fields = _PACKET.unpack(payload)
        command, send_type, recv_type, _reserve, dat = fields[:5]
        send_io, recv_io, bit_top, bit_mask, io_data, t_count, c_count = fields[5:12]
        tail = fields[12:]
        recv_types = (recv_type, tail[0], tail[3], tail[6])
        data = (dat, tail[2], tail[5], tail[8])
        return cls(
            command=command,
            send_type=send_type,
            recv_types=recv_types,
            data=data,
            send_io_type=send_io,
            recv_io_type=recv_io,
            bit_top=bit_top,
            bit_mask=bit_mask,
            io_data=io_data,
            t_count=t_count,
            c_count=c_count,
        )

    def monitor_pose(self, data_type: DataType) -> PoseData | None:
        """The monitor pose of the given type, if the packet carries one.

        Args:
            data_type: One of :data:`POSE_TYPES`.

        Returns:
            The pose from the first slot of that type, or None.

        Raises:
            ValueError: If ``data_type`` is not a pose type.
        """
        if data_type not in POSE_TYPES:
            raise ValueError(f"{data_type!r} is not a pose data type")
        for slot_type, block in zip(self.recv_types, self.data, strict=True):
            if slot_type == data_type:
                return PoseData.unpack(block)
        return None


def _monitor_request(monitors: tuple[DataType, ...]) -> tuple[int, int, int, int]:
    if len(monitors) > MONITOR_SLOTS:
        raise ValueError(f"at most {MONITOR_SLOTS} monitor types, got {len(monitors)}")
    padded = tuple(monitors) + (DataType.NULL,) * (MONITOR_SLOTS - len(monitors))
    return (int(padded[0]), int(padded[1]), int(padded[2]), int(padded[3]))


def null_command(counter: int, monitors: tuple[DataType, ...]) -> MxtPacket:
    """A null command: the robot does not move, the reply carries the requested monitors.

    Args:
        counter: CCount of this packet.
        monitors: Monitor data types requested for the reply, in slot order.

    Returns:
        The packet.
    """
    return MxtPacket(
        command=Command.NULL,
        send_type=DataType.NULL,
        recv_types=_monitor_request(monitors),
        c_count=counter & 0xFFFFFFFF,
    )


def move_pose_command(pose: PoseData, counter: int, monitors: tuple[DataType, ...]) -> MxtPacket:
    """A move command to a Cartesian pose.

    Args:
        pose: Target pose, with the structural flags of the controller's current pose.
        counter: CCount of this packet.
        monitors: Monitor data types requested for the reply, in slot order.

    Returns:
        The packet.
    """
    return MxtPacket(
        command=Command.MOVE,
        send_type=DataType.POSE,
        recv_types=_monitor_request(monitors),
        data=(pose.pack(), _EMPTY, _EMPTY, _EMPTY),
        c_count=counter & 0xFFFFFFFF,
    )


def end_command(counter: int) -> MxtPacket:
    """The end command: the controller leaves ``Mxt`` and the robot program continues.

    Args:
        counter: CCount of this packet.

    Returns:
        The packet.
    """
    return MxtPacket(command=Command.END, c_count=counter & 0xFFFFFFFF)
