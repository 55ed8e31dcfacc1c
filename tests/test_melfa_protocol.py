"""MXTCMD packing: sizes, field offsets and round trips."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from bt_insert.drivers.melfa_protocol import (
    PACKET_SIZE,
    Command,
    DataType,
    MxtPacket,
    PacketError,
    PoseData,
    end_command,
    move_pose_command,
    null_command,
    pack_joints,
    pack_pulses,
    unpack_joints,
    unpack_pulses,
)

POSE = PoseData((350.25, -12.5, 410.0, math.pi, 0.1, -1.2), 0.0, 0.0, 7, 0x00100000)


def test_every_packet_is_196_bytes() -> None:
    monitors = (DataType.POSE, DataType.ENCODER_POSE)
    assert PACKET_SIZE == 196
    assert len(null_command(0, monitors).pack()) == 196
    assert len(move_pose_command(POSE, 5, monitors).pack()) == 196
    assert len(end_command(9).pack()) == 196


def test_move_command_field_offsets_follow_the_c_struct() -> None:
    raw = move_pose_command(POSE, 0x01020304, (DataType.POSE, DataType.ENCODER_POSE)).pack()
    assert struct.unpack_from("<4H", raw, 0) == (1, 1, 1, 0)
    x, y, z, a, b, c, _l1, _l2, sflg1, sflg2 = struct.unpack_from("<8f2I", raw, 8)
    assert (x, y, z) == pytest.approx(POSE.xyzabc[:3])
    assert (a, b, c) == pytest.approx(POSE.xyzabc[3:], abs=1e-6)
    assert (sflg1, sflg2) == (7, 0x00100000)
    # Six u16 I/O fields at 48, CCount at 60, then RecvType1 at 64.
    assert struct.unpack_from("<I", raw, 60) == (0x01020304,)
    assert struct.unpack_from("<H", raw, 64) == (DataType.ENCODER_POSE,)
    assert struct.unpack_from("<H", raw, 64 + 44) == (DataType.NULL,)


def test_round_trip_keeps_every_field() -> None:
    packet = MxtPacket(
        command=Command.MOVE,
        send_type=DataType.JOINT,
        recv_types=(DataType.JOINT, DataType.POSE, DataType.PULSE, DataType.CURRENT_FEEDBACK),
        data=(
            pack_joints((0.1, -0.2, 1.5, 0.0, 1.57, 0.3)),
            POSE.pack(),
            pack_pulses((1, -2, 3, -4, 5, -6, 7, -8)),
            pack_pulses((10, 20)),
        ),
        send_io_type=1,
        recv_io_type=2,
        bit_top=10200,
        bit_mask=0xFFFF,
        io_data=0x1234,
        t_count=3,
        c_count=2**32 - 1,
    )
    decoded = MxtPacket.unpack(packet.pack())
    assert decoded == packet
    assert unpack_joints(decoded.data[0])[:6] == pytest.approx((0.1, -0.2, 1.5, 0.0, 1.57, 0.3))
    assert unpack_pulses(decoded.data[2]) == (1, -2, 3, -4, 5, -6, 7, -8)
    assert decoded.monitor_pose(DataType.POSE) == PoseData.unpack(POSE.pack())


def test_pose_round_trip_is_float32_exact() -> None:
    decoded = PoseData.unpack(POSE.pack())
    expected = np.asarray(POSE.xyzabc, dtype=np.float32).astype(float)
    assert np.array_equal(np.asarray(decoded.xyzabc), expected)
    assert (decoded.sflg1, decoded.sflg2) == (POSE.sflg1, POSE.sflg2)


def test_counter_wraps_at_32_bits() -> None:
    packet = null_command(2**32 + 5, (DataType.POSE,))
    assert MxtPacket.unpack(packet.pack()).c_count == 5


@pytest.mark.parametrize("size", [0, 100, 195, 197, 512])
def test_wrong_size_is_rejected(size: int) -> None:
    with pytest.raises(PacketError, match=f"196 bytes, got {size}"):
        MxtPacket.unpack(bytes(size))


def test_out_of_range_field_is_rejected() -> None:
    with pytest.raises(PacketError, match="out of range"):
        MxtPacket(command=70000).pack()


def test_monitor_pose_absent_and_wrong_type() -> None:
    packet = null_command(0, (DataType.JOINT,))
    assert packet.monitor_pose(DataType.POSE) is None
    with pytest.raises(ValueError, match="not a pose"):
        packet.monitor_pose(DataType.JOINT)
