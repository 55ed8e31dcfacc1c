"""``bt-insert cell check`` and ``cell melfa-program`` on the example and on broken configs."""

from __future__ import annotations

import importlib.util
import threading
import time
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
import yaml

from bt_insert.cli import main
from bt_insert.config import config_from_dict
from bt_insert.drivers.melfa_protocol import Command
from bt_insert.errors import DeviceError
from bt_insert.factory import build_cell
from bt_insert.sim.melfa_emulator import MelfaEmulator
from bt_insert.sim.rft_device import SimulatedRFT

EXAMPLE = resources.files("bt_insert") / "data" / "cell_melfa_rv4frl.yaml"


def example_data() -> dict[str, Any]:
    data = yaml.safe_load(EXAMPLE.read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


@pytest.fixture
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A folder holding the peg photographs the example config names (relative to the
    folder of the cell file written into it), also the working directory."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "peg_views").mkdir()
    for name in ("cross_section.png", "angled.png"):
        shipped = EXAMPLE.parent / "peg_views" / name  # type: ignore[attr-defined]
        (tmp_path / "peg_views" / name).write_bytes(shipped.read_bytes())
    return tmp_path


def write(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run_check(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, list[str]]:
    code = main(["cell", "check", *argv])
    return code, capsys.readouterr().out.splitlines()


def test_the_shipped_example_passes_where_it_is(capsys: pytest.CaptureFixture[str]) -> None:
    code, lines = run_check(capsys, str(EXAMPLE))
    assert code == 0, lines
    peg = [line for line in lines if line.split()[1] == "peg"]
    assert len(peg) == 2 and all(line.startswith("ok") and "(256x256)" in line for line in peg)


def test_example_config_passes(workdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Copied next to its peg photographs, as docs/real-cell.md says to.
    path = workdir / "CELL.yaml"
    path.write_text(EXAMPLE.read_text(encoding="utf-8"))
    code, lines = run_check(capsys, str(path))
    assert code == 0, lines
    levels = {line.split()[1]: line.split()[0] for line in lines}
    assert levels["robot"] == levels["motion"] == levels["ft"] == levels["camera"] == "ok"
    assert levels["hand-eye"] == "warn"  # the example ships the placeholder transform
    assert levels["tare"] == "warn"  # and no identified payload
    assert not any(line.startswith("error") for line in lines)


@pytest.mark.parametrize(
    ("ft", "level", "words"),
    [
        ({"tare": "off"}, "warn", "neither cell.ft.offset nor cell.ft.payload"),
        ({"payload": {"mass_kg": 0.8, "cog_mm": [0, 0, 60]}}, "ok", "payload 0.800 kg"),
    ],
)
def test_the_tare_and_payload_are_reported(
    workdir: Path, capsys: pytest.CaptureFixture[str], ft: dict[str, Any], level: str, words: str
) -> None:
    data = example_data()
    data["cell"]["ft"].update(ft)
    path = write(workdir / "CELL.yaml", data)
    _, lines = run_check(capsys, str(path))
    (line,) = [line for line in lines if line.split()[1] == "tare"]
    assert line.startswith(level) and words in line


def test_missing_peg_views_name_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path / "cell.yaml", example_data())
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert any("error peg      views.peg.cross_section: no file" in line for line in lines)


def test_a_peg_view_that_is_not_an_image_is_bad_input(
    workdir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (workdir / "peg_views" / "angled.png").write_bytes(b"\x89PNG")
    code, lines = run_check(capsys, str(write(workdir / "cell.yaml", example_data())))
    assert code == 2
    assert any(
        line.startswith("error peg") and "views.peg.angled: peg angled view: cannot read" in line
        for line in lines
    ), lines


def test_connect_without_hardware_is_a_device_fault(
    workdir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import socket

    data = example_data()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # nothing answers there once the block ends
    data["cell"]["robot"].update(
        {"address": "127.0.0.1", "pc_address": "127.0.0.1", "port": port, "connect_timeout_s": 0.2}
    )
    data["cell"]["ft"].update({"interface": "socketcan", "channel": "bt-insert-no-such-can"})
    code, lines = run_check(capsys, str(write(workdir / "cell.yaml", data)), "--connect")
    assert code == 3, lines
    assert not any(line.startswith("error") and line.split()[1] == "config" for line in lines)
    errors = [line.split()[1] for line in lines if line.startswith("error")]
    assert errors == ["robot", "ft", "camera"], lines


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        ({"robot": {"controller": "Q"}}, r"cell: Value error, cycle_time_s 0.0035 does not match"),
        ({"robot": {"address": "robot.local"}}, "cell.robot.address: Value error, must be an IP"),
        ({"robot": {"speed": 3}}, "cell.robot.speed: Extra inputs are not permitted"),
        ({"robot": {"max_step_mm": 0}}, "cell.robot.max_step_mm: Input should be greater than 0"),
        ({"camera": {"driver": "kinect"}}, "cell.camera.driver: Input should be 'realsense'"),
        (
            {"T_tool_camera": [[1, 0], [0, 1]]},
            "cell.T_tool_camera: Value error, T_tool_camera must",
        ),
    ],
)
def test_invalid_config_names_the_key_path(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], edit: dict[str, Any], expected: str
) -> None:
    data = example_data()
    for key, value in edit.items():
        if isinstance(value, dict):
            data["cell"][key].update(value)
        else:
            data["cell"][key] = value
    path = write(tmp_path / "cell.yaml", data)
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert any(line.startswith("error config") and expected in line for line in lines), lines


@pytest.mark.parametrize(
    ("section", "edit", "expected"),
    [
        ("motion", {"max_velocity_mm_s": 600.0}, "motion.max_velocity_mm_s 600.0 moves 2.100 mm"),
        ("motion", {"max_angular_velocity_rad_s": 6.0}, "more than cell.robot.max_step_deg 1.0"),
        ("cell.ft", {"interface": "virtual"}, "cell.ft.interface is 'virtual'"),
        ("cell.camera", {"fps": 60}, "(cell.camera.fps)"),
        ("views.peg", {"source": "camera"}, "the real cell has no peg camera"),
        ("detection", {"segmenter": "fastsam"}, "needs detection.weights (not set)"),
    ],
)
def test_inconsistent_settings_are_errors(
    workdir: Path,
    capsys: pytest.CaptureFixture[str],
    section: str,
    edit: dict[str, Any],
    expected: str,
) -> None:
    data = example_data()
    node = data
    for part in section.split("."):
        node = node[part]
    node.update(edit)
    path = write(workdir / "cell.yaml", data)
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert any(line.startswith("error") and expected in line for line in lines), lines


@pytest.fixture
def simulated_ft() -> Iterator[str]:
    """A simulated RFT sensor served on a virtual CAN channel; yields the channel."""
    channel = f"cellcheck-{id(object())}"
    bus = can.Bus(interface="virtual", channel=channel)
    device = SimulatedRFT(bus, lambda: np.array([0.5, -0.2, -2.0, 0.01, 0.0, -0.02]))
    done = threading.Event()

    def serve() -> None:
        while not done.is_set():
            device.step(time.monotonic())
            done.wait(0.0005)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield channel
    done.set()
    thread.join(timeout=5.0)
    bus.shutdown()


def test_connect_reaches_each_device_in_turn(
    workdir: Path, capsys: pytest.CaptureFixture[str], simulated_ft: str
) -> None:
    data = example_data()
    data["cell"]["ft"].update({"interface": "virtual", "channel": simulated_ft})
    with MelfaEmulator(xyzabc=(400.0, 10.0, 300.0, np.pi, 0.0, 0.0)) as emulator:
        data["cell"]["robot"].update(
            {"address": "127.0.0.1", "pc_address": "127.0.0.1", "port": emulator.port}
        )
        path = write(workdir / "cell.yaml", data)
        code, lines = run_check(capsys, str(path), "--connect")
        assert not emulator.ended.is_set()  # the check leaves Mxt running
    assert code == 2  # the virtual bus is a setting's error (the missing camera a device's)
    reached = [line for line in lines if "answered" in line or "RealSense camera:" in line]
    assert reached[0].startswith("ok    robot")
    assert "tool at (400.0, 10.0, 300.0) mm" in reached[0]
    assert reached[1].startswith("ok    ft")
    assert "F (0.50, -0.20, -2.00) N" in reached[1]
    assert reached[2].startswith("error camera")
    assert "pip install -e '.[realsense]'" in reached[2] or "no device" in reached[2]


def test_melfa_program_uses_the_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = example_data()
    data["cell"]["robot"].update({"pc_address": "10.1.2.3", "filter_ms": 5, "controller": "Q"})
    data["cell"]["cycle_time_s"] = 0.0071
    path = write(tmp_path / "cell.yaml", data)
    assert main(["cell", "melfa-program", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert '5 Open "ENET:10.1.2.3" As #1' in lines
    assert "6 Mxt 1,0,5" in lines
    assert any("7.1 ms cycle (Q-type controller)" in line for line in lines)
    assert main(["cell", "melfa-program", "--pc-address", "not-an-ip"]) == 2
    assert "cell.robot.pc_address" in capsys.readouterr().err


def test_real_cell_releases_opened_devices_when_one_fails(workdir: Path, simulated_ft: str) -> None:
    data = example_data()
    data["cell"]["ft"].update({"interface": "virtual", "channel": simulated_ft})
    with MelfaEmulator() as emulator:
        data["cell"]["robot"].update(
            {"address": "127.0.0.1", "pc_address": "127.0.0.1", "port": emulator.port}
        )
        config = config_from_dict(data, "cell.yaml")
        if importlib.util.find_spec("pyrealsense2") is None:
            expected = r"pip install -e '\.\[realsense\]'"
        else:
            expected = "RealSense camera"
        with pytest.raises(DeviceError, match=expected):
            build_cell(config)
        assert emulator.ended.wait(1.0)  # the robot was connected, then ended
        assert emulator.received[0].command == Command.NULL
