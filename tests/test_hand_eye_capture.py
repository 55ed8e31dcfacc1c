"""``bt-insert cell calibrate --capture``: the board found in an image, the outlier
rejection, and the whole capture on the simulated cell recovering the injected hand-eye
error."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bt_insert.cell import CameraIntrinsics
from bt_insert.cli import main
from bt_insert.cli.calibration import calibrate_without_outliers
from bt_insert.config import load_config
from bt_insert.geometry import compose, invert, make_transform, rot_x, rot_y, rot_z
from bt_insert.perception.charuco import CharucoSpec, detect_board
from bt_insert.sim.board import PX_PER_MM, draw_board
from bt_insert.sim.errors import draw_cell_errors


def rotation_error_deg(A: np.ndarray, B: np.ndarray) -> float:
    cosine = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cosine))))


SIM_CELL = """\
# A simulated cell: its hand-eye error is drawn from sim.seed.
cell:
  kind: sim
sim:
  seed: 2
"""


def test_a_drawn_board_is_found_where_it_lies() -> None:
    spec = CharucoSpec()
    K = CameraIntrinsics.d435_1280x720()
    T = make_transform(rot_x(math.radians(20.0)) @ rot_y(math.radians(-15.0)), [-90, -70, 420])
    blank = np.full((K.height, K.width, 3), 90, dtype=np.uint8)
    rgb = draw_board(blank, spec.image(PX_PER_MM), K, T, np.random.default_rng(0))
    view = detect_board(rgb, K, spec)
    assert view is not None and view.corners == 24 and view.reprojection_px < 0.5
    np.testing.assert_allclose(view.T_camera_board[:3, 3], T[:3, 3], atol=0.5)
    assert rotation_error_deg(view.T_camera_board, T) < 0.2
    # Its back shows nothing, and an empty image has no board.
    flipped = T @ make_transform(rot_x(math.pi))
    back = draw_board(blank, spec.image(PX_PER_MM), K, flipped, np.random.default_rng(0))
    assert detect_board(back, K, spec) is None and detect_board(blank, K, spec) is None


def test_an_outlying_station_is_dropped() -> None:
    rng = np.random.default_rng(1)
    X = make_transform(rot_z(0.05) @ rot_x(0.02), [-60.0, 1.0, -80.0])
    T_base_target = make_transform(rot_x(math.pi), [400.0, 0.0, 0.0])
    tools, targets = [], []
    for k in range(10):
        R = rot_z(0.6 * k) @ rot_x(math.pi + 0.3 * math.sin(k)) @ rot_y(0.25 * math.cos(k))
        tool = make_transform(R, [400 + 30 * math.cos(k), 30 * math.sin(k), 400.0])
        target = compose(invert(X), invert(tool), T_base_target)
        target[:3, 3] += rng.normal(0.0, 0.05, 3)
        tools.append(tool)
        targets.append(target)
    targets[4] = targets[4].copy()
    targets[4][:3, 3] += [6.0, -4.0, 3.0]  # a blurred board pose
    result, dropped = calibrate_without_outliers(tools, targets)
    assert dropped == [4] and result.stations == 9
    np.testing.assert_allclose(result.T_tool_camera[:3, 3], X[:3, 3], atol=0.2)


@pytest.mark.episode
def test_the_capture_recovers_the_simulated_hand_eye_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cell = tmp_path / "cell.yaml"
    cell.write_text(SIM_CELL)
    config = load_config(cell)
    truth = config.cell.hand_eye @ draw_cell_errors(config.sim, config.cell.cycle_time_s).hand_eye
    injected_mm = float(np.linalg.norm(truth[:3, 3] - config.cell.hand_eye[:3, 3]))
    injected_deg = rotation_error_deg(truth, config.cell.hand_eye)
    assert main(["cell", "calibrate", "--capture", str(cell)]) == 0
    out = capsys.readouterr().out
    assert "found at 11 of 11 stations" in out and "station 11:" in out
    found = load_config(cell).cell.hand_eye
    # The robot's own positioning error (0.6 mm RMS) limits what any calibration recovers.
    error_mm = float(np.linalg.norm(found[:3, 3] - truth[:3, 3]))
    assert error_mm < 0.5 and error_mm < injected_mm / 3.0
    assert rotation_error_deg(found, truth) < min(0.1, injected_deg / 2.0)
    assert cell.read_text().startswith("# A simulated cell")


def test_calibrate_needs_files_or_a_capture(tmp_path: Path) -> None:
    assert main(["cell", "calibrate", "--poses", str(tmp_path / "p.yaml")]) == 2
