"""MelfaRobot against the loopback controller emulator."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from bt_insert.cell import Robot
from bt_insert.config import RobotDriverConfig
from bt_insert.drivers.melfa import MelfaRobot, setpoint_step, unwrap_angles
from bt_insert.drivers.melfa_protocol import Command, DataType, PoseData
from bt_insert.errors import DeviceError
from bt_insert.geometry import (
    make_transform,
    rot_x,
    rot_z,
    transform_from_xyzabc,
    xyzabc_from_transform,
)
from bt_insert.sim.melfa_emulator import DEFAULT_SFLG1, DEFAULT_SFLG2, Fault, MelfaEmulator

START = (350.0, 20.0, 450.0, math.pi, 0.0, 0.3)


@pytest.fixture
def emulator() -> Iterator[MelfaEmulator]:
    with MelfaEmulator(xyzabc=START) as emu:
        yield emu


def make_robot(port: int, **overrides: object) -> MelfaRobot:
    # A reply window of 20 cycles keeps scheduling hiccups of a loaded test machine from
    # counting as lost replies; the injected faults never answer at all.
    settings: dict[str, object] = {
        "address": "127.0.0.1",
        "pc_address": "127.0.0.1",
        "port": port,
        "controller": "Q",
        "connect_timeout_s": 1.0,
        "reply_window_periods": 20.0,
    }
    settings.update(overrides)
    return MelfaRobot(RobotDriverConfig.model_validate(settings))


@pytest.fixture
def robot(emulator: MelfaEmulator) -> Iterator[MelfaRobot]:
    robot = make_robot(emulator.port)
    robot.connect()
    yield robot
    robot.close()


def test_implements_the_robot_protocol(robot: MelfaRobot) -> None:
    assert isinstance(robot, Robot)
    assert robot.cycle_time == pytest.approx(0.0071)


def test_handshake_sends_a_null_command_and_reads_the_pose(
    emulator: MelfaEmulator, robot: MelfaRobot
) -> None:
    first = emulator.received[0]
    assert first.command == Command.NULL
    assert first.c_count == 0
    assert first.recv_types[:2] == (DataType.POSE, DataType.ENCODER_POSE)
    assert np.allclose(robot.read_pose(), transform_from_xyzabc(START), atol=1e-4)


def test_streaming_follows_the_commands(emulator: MelfaEmulator, robot: MelfaRobot) -> None:
    start = robot.read_pose()
    n = 200
    for k in range(1, n + 1):
        target = start.copy()
        target[:3, 3] += np.array([0.2, -0.1, -0.15]) * k
        target[:3, :3] = rot_z(math.radians(0.05 * k)) @ start[:3, :3]
        robot.command(target)
    moves = emulator.moves()
    assert len(moves) == n
    assert [packet.c_count for packet in moves] == list(range(1, n + 1))
    flags = {(PoseData.unpack(p.data[0]).sflg1, PoseData.unpack(p.data[0]).sflg2) for p in moves}
    assert flags == {(DEFAULT_SFLG1, DEFAULT_SFLG2)}
    final = robot.read_pose()
    assert final[:3, 3] == pytest.approx(start[:3, 3] + np.array([40.0, -20.0, -30.0]), abs=1e-3)
    assert np.allclose(final[:3, :3], rot_z(math.radians(10.0)) @ start[:3, :3], atol=1e-5)
    assert np.allclose(transform_from_xyzabc(emulator.pose), final, atol=1e-4)
    assert robot.stats.replies == n + 1
    assert robot.stats.missed == robot.stats.malformed == robot.stats.wrong_counter == 0


def test_tool_down_a_does_not_flip_sign(emulator: MelfaEmulator, robot: MelfaRobot) -> None:
    # Tool-down poses have a near +-pi: tilt noise of alternating sign flips the converted a
    # between +pi-e and -pi+e, which the driver must send as values near +pi.
    x, y, z = robot.read_pose()[:3, 3]
    for k in range(1, 20):
        tilt = 1e-4 * (-1) ** k
        target = make_transform(rot_z(0.3) @ rot_x(math.pi + tilt), [x + 0.1 * k, y, z])
        assert abs(abs(xyzabc_from_transform(target)[3]) - math.pi) < 1e-3
        robot.command(target)
    a_values = [PoseData.unpack(p.data[0]).xyzabc[3] for p in emulator.moves()]
    assert all(a == pytest.approx(math.pi, abs=1e-3) for a in a_values)


def test_world_base_transform_is_applied(emulator: MelfaEmulator) -> None:
    T_world_base = make_transform(rot_z(math.pi / 2), [100.0, 0.0, 50.0])
    robot = make_robot(emulator.port, T_world_base=T_world_base.tolist())
    robot.connect()
    try:
        measured = robot.read_pose()
        assert measured[:3, 3] == pytest.approx([100.0 - 20.0, 350.0, 500.0], abs=1e-3)
        target = measured.copy()
        target[1, 3] += 0.5  # world +y is base +x
        robot.command(target)
        assert emulator.pose[:3] == pytest.approx([350.5, 20.0, 450.0], abs=1e-3)
    finally:
        robot.close()


def test_one_lost_reply_is_tolerated(emulator: MelfaEmulator, robot: MelfaRobot) -> None:
    base = robot.read_pose()
    emulator.inject(3, Fault.LOST)
    for k in range(1, 8):
        target = base.copy()
        target[0, 3] += 0.1 * k
        robot.command(target)
    assert robot.fault is None
    assert robot.stats.missed == 1
    assert robot.read_pose()[0, 3] == pytest.approx(base[0, 3] + 0.7, abs=1e-3)


def test_two_lost_replies_fault_and_stop_streaming(
    emulator: MelfaEmulator, robot: MelfaRobot
) -> None:
    base = robot.read_pose()
    emulator.inject(2, Fault.LOST)
    emulator.inject(3, Fault.LOST)
    robot.command(base)
    robot.command(base)
    with pytest.raises(DeviceError, match="no valid reply to 2 consecutive commands"):
        robot.command(base)
    assert robot.fault is not None and "streaming stopped" in robot.fault
    sent = len(emulator.moves())
    with pytest.raises(DeviceError, match="no valid reply"):
        robot.command(base)
    assert len(emulator.moves()) == sent
    robot.close()
    robot.connect()  # A new handshake clears the fault.
    assert robot.fault is None
    robot.command(base)
    assert len(emulator.moves()) == sent + 1


def test_late_reply_is_rejected_by_its_counter(emulator: MelfaEmulator, robot: MelfaRobot) -> None:
    base = robot.read_pose()
    emulator.inject(2, Fault.LATE)
    for k in range(1, 5):
        target = base.copy()
        target[2, 3] -= 0.2 * k
        robot.command(target)
    assert robot.fault is None
    assert robot.stats.missed == 1
    assert robot.stats.wrong_counter == 1
    assert robot.read_pose()[2, 3] == pytest.approx(base[2, 3] - 0.8, abs=1e-3)


@pytest.mark.parametrize(
    ("fault", "counter"), [(Fault.SHORT, "malformed"), (Fault.WRONG_COUNTER, "wrong_counter")]
)
def test_bad_reply_is_rejected_and_counted(
    emulator: MelfaEmulator, robot: MelfaRobot, fault: Fault, counter: str
) -> None:
    base = robot.read_pose()
    emulator.inject(1, fault)
    robot.command(base)
    assert getattr(robot.stats, counter) == 1
    assert robot.stats.missed == 0


@pytest.mark.parametrize("fault", [Fault.GARBAGE, Fault.DROPPED_POSE])
def test_replies_with_impossible_poses_are_rejected(
    emulator: MelfaEmulator, robot: MelfaRobot, fault: Fault
) -> None:
    # Garbage carrying the right CCount must not become the measured pose: a pose that
    # "dropped" 30 mm in one cycle would read as a peg falling into its hole.
    base = robot.read_pose()
    emulator.inject(1, fault)
    emulator.inject(2, fault)
    robot.command(base)
    assert robot.stats.implausible == 1 and robot.stats.missed == 1
    assert robot.read_pose() == pytest.approx(base, abs=1e-4)
    with pytest.raises(DeviceError, match="no valid reply"):
        robot.command(base)
    assert robot.fault is not None and robot.stats.implausible == 2


def test_socket_binds_to_the_configured_pc_address(emulator: MelfaEmulator) -> None:
    robot = make_robot(emulator.port)
    robot.connect()
    try:
        assert robot._sock is not None
        assert robot._sock.getsockname()[0] == "127.0.0.1"
    finally:
        robot.close()
    unreachable = make_robot(emulator.port, pc_address="192.0.2.1")  # TEST-NET, not local
    with pytest.raises(DeviceError, match=r"pc_address 192\.0\.2\.1 is not an address of this PC"):
        unreachable.connect()


def test_only_malformed_replies_fault(emulator: MelfaEmulator, robot: MelfaRobot) -> None:
    base = robot.read_pose()
    emulator.inject(1, Fault.SHORT_ONLY)
    emulator.inject(2, Fault.SHORT_ONLY)
    robot.command(base)
    with pytest.raises(DeviceError, match="no valid reply"):
        robot.command(base)
    assert robot.stats.malformed == 2


def test_jump_is_refused_before_sending(emulator: MelfaEmulator, robot: MelfaRobot) -> None:
    base = robot.read_pose()
    target = base.copy()
    target[0, 3] += 5.0
    with pytest.raises(DeviceError, match=r"5\.000 mm.*max_step_mm = 1\.5 mm"):
        robot.command(target)
    turned = base.copy()
    turned[:3, :3] = rot_z(math.radians(2.0)) @ base[:3, :3]
    with pytest.raises(DeviceError, match=r"2\.000 deg.*max_step_deg = 1\.0 deg"):
        robot.command(turned)
    broken = base.copy()
    broken[2, 3] = np.nan
    with pytest.raises(DeviceError, match="not a finite pose"):
        robot.command(broken)
    assert emulator.moves() == []
    robot.command(base)  # A refusal does not fault the link.
    assert len(emulator.moves()) == 1


def test_close_sends_the_end_command(emulator: MelfaEmulator) -> None:
    robot = make_robot(emulator.port)
    robot.connect()
    robot.command(robot.read_pose())
    robot.close()
    assert emulator.ended.wait(1.0)
    assert emulator.received[-1].command == Command.END
    robot.close()
    with pytest.raises(DeviceError, match="not connected"):
        robot.command(np.eye(4))


def test_handshake_without_controller_names_the_program(emulator: MelfaEmulator) -> None:
    port = emulator.port
    emulator.stop()
    robot = make_robot(port, connect_timeout_s=0.05)
    with pytest.raises(DeviceError, match="melfa-program"):
        robot.connect()
    assert not robot.connected


def test_unwrap_and_step_helpers() -> None:
    ref = np.array([0.0, 0.0, 0.0, math.pi - 0.01, 0.0, -math.pi + 0.01])
    raw = np.array([0.0, 0.0, 0.0, -math.pi + 0.01, 0.0, math.pi - 0.01])
    out = unwrap_angles(raw, ref)
    assert out[3] == pytest.approx(math.pi + 0.01)
    assert out[5] == pytest.approx(-math.pi - 0.01)
    distance, angle = setpoint_step(ref, out)
    assert distance == 0.0
    assert angle == pytest.approx(math.degrees(0.02 * math.sqrt(2)), rel=1e-3)


def test_handshake_reports_rejected_answers(emulator: MelfaEmulator) -> None:
    emulator.inject(0, Fault.SHORT_ONLY)
    robot = make_robot(emulator.port, connect_timeout_s=0.3, reply_window_periods=100.0)
    with pytest.raises(DeviceError, match="1 datagrams of the wrong size"):
        robot.connect()
