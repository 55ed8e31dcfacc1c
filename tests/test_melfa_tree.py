"""The full insertion tree driving the arm through the MELFA driver and the emulator.

The simulated cell supplies the camera, the contact model and the RFT device on a virtual
CAN bus; its arm sits behind the loopback controller, so every setpoint of the control
loop goes out as an MXTCMD move command and every measured pose comes back in a reply.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from three_holes import three_holes_config

from bt_insert.config import RobotDriverConfig
from bt_insert.drivers.melfa import MelfaRobot
from bt_insert.drivers.melfa_protocol import Command
from bt_insert.errors import Outcome
from bt_insert.factory import build_cell
from bt_insert.runner import run_episode
from bt_insert.sim.melfa_emulator import MelfaEmulator


@pytest.mark.episode
def test_insertion_tree_runs_through_the_melfa_driver(tmp_path: Path) -> None:
    # A Q-type controller's 7.1 ms cycle halves the exchanges of the episode.
    config = three_holes_config(cell__cycle_time_s=0.0071)
    cell = build_cell(config)
    sim_arm = cell.robot
    emulator = MelfaEmulator(arm=sim_arm).start()
    settings = RobotDriverConfig(
        address="127.0.0.1",
        pc_address="127.0.0.1",
        port=emulator.port,
        controller="Q",
        reply_window_periods=30.0,
    )
    robot = MelfaRobot(settings)
    try:
        robot.connect()
    except BaseException:
        emulator.stop()
        cell.close()
        raise
    cell.closers.append(emulator.stop)
    cell.closers.append(robot.close)
    cell.robot = robot

    result = run_episode(config, tmp_path, lambda _: cell)

    assert result.outcome == Outcome.INSERTED, result.reason
    moves = emulator.moves()
    assert len(moves) > 500
    assert [packet.c_count for packet in moves] == list(range(1, len(moves) + 1))
    assert emulator.received[-1].command == Command.END
    assert emulator.alarm is None
    assert robot.stats.wrong_counter == robot.stats.malformed == 0
