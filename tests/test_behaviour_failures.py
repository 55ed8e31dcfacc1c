"""Behaviours fail, they do not crash: missing inputs and exceptions end in FAILURE.

Every leaf behaviour of the package is ticked alone on an empty blackboard; those that
read inputs must fail with a message naming a missing key and its writer (from the
schema), the others must run. Exceptions raised inside a behaviour, its job or its
terminate() become FAILURE with the exception in the feedback and in the context's
error records; a SafetyAbort still stops the tree.
"""

from __future__ import annotations

import importlib
import inspect
import json
import pkgutil
from collections.abc import Callable
from pathlib import Path

import py_trees
import pytest
from py_trees.common import Status

import bt_insert.behaviours
from bt_insert import blackboard
from bt_insert.behaviours.base import ContextBehaviour, WorkerBehaviour
from bt_insert.behaviours.context import Context
from bt_insert.behaviours.perception import MoveToOverview
from bt_insert.cell import RGBDFrame
from bt_insert.errors import DeviceError, Outcome, SafetyAbort
from bt_insert.motion.control_loop import MotionHandle
from bt_insert.runner import build_services, format_summary, run_tree
from bt_insert.testing import settle, simulated_context, tick_times, tick_until_done
from bt_insert.trees.insertion import create_root


def _package_behaviours() -> list[type[ContextBehaviour]]:
    """Every behaviour class of bt_insert.behaviours that no other behaviour extends."""
    found: list[type[ContextBehaviour]] = []
    for module_info in pkgutil.iter_modules(bt_insert.behaviours.__path__):
        module = importlib.import_module(f"bt_insert.behaviours.{module_info.name}")
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if issubclass(cls, ContextBehaviour) and cls.__module__ == module.__name__:
                found.append(cls)
    return sorted(
        (c for c in found if not any(o is not c and issubclass(o, c) for o in found)),
        key=lambda c: c.__name__,
    )


BEHAVIOURS = _package_behaviours()


def _instance(cls: type[ContextBehaviour]) -> ContextBehaviour:
    """The behaviour with its required arguments (hole and yaw ranks) at 0."""
    required = [
        p
        for p in inspect.signature(cls).parameters.values()
        if p.default is inspect.Parameter.empty
    ]
    return cls(**{p.name: 0 for p in required})


def _reads(behaviour: py_trees.behaviour.Behaviour) -> list[blackboard.KeySpec]:
    paths = {path for client in behaviour.blackboards for path in client.read}
    return [spec for spec in blackboard.KEYS.values() if spec.path in paths]


def test_every_behaviour_module_is_covered() -> None:
    names = {cls.__name__ for cls in BEHAVIOURS}
    assert {"Approach", "Contact", "Spiral", "VerifyInserted", "ForceGuard"} <= names
    assert {"DetectHoles", "CaptureViews", "RankHoles", "EstimateYaw", "Retract"} <= names


@pytest.mark.parametrize("cls", BEHAVIOURS, ids=lambda cls: cls.__name__)
def test_behaviour_alone_without_inputs_fails_naming_the_missing_key(
    cls: type[ContextBehaviour], sim_context: Context
) -> None:
    behaviour = _instance(cls)
    reads = _reads(behaviour)
    if not reads:
        # Nothing to miss: it runs on an empty blackboard.
        tree = py_trees.trees.BehaviourTree(behaviour)
        tree.setup(context=sim_context)
        tree.tick()
        assert behaviour.status == Status.RUNNING, behaviour.feedback_message
        return
    tick_until_done(behaviour, sim_context, max_ticks=50)
    message = behaviour.feedback_message
    assert behaviour.status == Status.FAILURE
    named = [spec for spec in reads if spec.path in message]
    assert named, f"{message!r} names none of {[s.path for s in reads]}"
    assert message.startswith("missing blackboard input")
    assert f"written by {named[0].written_by}" in message
    assert [(e.behaviour, e.exception) for e in sim_context.errors] == [
        (behaviour.name, "MissingInputError")
    ]


class Exploding(ContextBehaviour):
    """Raises from the method named ``where``; otherwise runs forever."""

    def __init__(self, where: str, error: Exception) -> None:
        super().__init__("Exploding")
        self.where = where
        self.error = error
        self.terminated: list[Status] = []

    def initialise(self) -> None:
        if self.where == "initialise":
            raise self.error

    def update(self) -> Status:
        if self.where == "update":
            raise self.error
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        self.terminated.append(new_status)
        if self.where == "terminate":
            raise self.error


@pytest.mark.parametrize("where", ["initialise", "update"])
def test_an_exception_in_a_behaviour_becomes_failure_and_is_recorded(
    where: str, sim_context: Context
) -> None:
    behaviour = Exploding(where, ValueError("no such thing"))
    tick_until_done(behaviour, sim_context, max_ticks=3)
    assert behaviour.status == Status.FAILURE
    assert behaviour.feedback_message == "ValueError: no such thing"
    assert behaviour.terminated == [Status.FAILURE]  # its clean-up still ran
    (error,) = sim_context.errors
    assert (error.behaviour, error.exception, error.message) == (
        "Exploding",
        "ValueError",
        "no such thing",
    )
    assert error.location.endswith(f"in {where}") and not error.device_fault
    assert error.time_s == sim_context.cell.clock.now()


def test_an_exception_in_terminate_during_preemption_is_recorded(sim_context: Context) -> None:
    behaviour = Exploding("terminate", RuntimeError("stuck"))
    tree = py_trees.trees.BehaviourTree(behaviour)
    tree.setup(context=sim_context)
    tree.tick()
    assert behaviour.status == Status.RUNNING
    behaviour.stop(Status.INVALID)  # what a parent does when it preempts
    assert behaviour.status == Status.INVALID
    assert [(e.exception, e.message) for e in sim_context.errors] == [("RuntimeError", "stuck")]


def test_a_safety_abort_still_stops_the_tree(sim_context: Context) -> None:
    behaviour = Exploding("update", SafetyAbort("workspace left"))
    tree = py_trees.trees.BehaviourTree(behaviour)
    tree.setup(context=sim_context)
    with pytest.raises(SafetyAbort, match="workspace left"):
        tree.tick()


class FailingJob(WorkerBehaviour[float]):
    def __init__(self) -> None:
        super().__init__("Failing Job")

    def prepare(self) -> Callable[[], float]:
        def job() -> float:
            return 1.0 / 0.0

        return job

    def on_result(self, result: float) -> Status:
        return Status.SUCCESS


def test_an_exception_in_a_job_fails_the_behaviour(sim_context: Context) -> None:
    behaviour = FailingJob()
    tick_until_done(behaviour, sim_context, max_ticks=5)
    assert behaviour.status == Status.FAILURE
    assert behaviour.feedback_message == "ZeroDivisionError: float division by zero"
    (error,) = sim_context.errors
    assert error.location.endswith("in job")


class BrokenProgress(MoveToOverview):
    """A move whose progress report raises once the motion is under way."""

    def progress(self, handle: MotionHandle) -> str:
        raise KeyError("progress")


def test_an_exception_while_moving_fails_and_cancels_the_motion(sim_context: Context) -> None:
    behaviour = BrokenProgress()
    tree = py_trees.trees.BehaviourTree(behaviour)
    tree.setup(context=sim_context)
    tick_times(tree, sim_context, 3)
    assert behaviour.status == Status.FAILURE
    assert behaviour.handle is not None and behaviour.handle.status.name == "CANCELLED"
    settle(sim_context)


class UnpluggedCamera:
    """The simulated camera, until its cable comes out."""

    def __init__(self, inner: object) -> None:
        self.inner = inner

    def capture(self, region: object = None) -> RGBDFrame:
        raise DeviceError("camera: no frame within 1.0 s (USB link lost)")

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)


@pytest.mark.episode
def test_a_device_fault_in_a_behaviour_ends_the_episode_with_exit_3(tmp_path: Path) -> None:
    from three_holes import three_holes_config

    from bt_insert.factory import build_cell

    config = three_holes_config()
    cell = build_cell(config)
    cell.camera = UnpluggedCamera(cell.camera)  # type: ignore[assignment]
    py_trees.blackboard.Blackboard.clear()
    result = run_tree(create_root(config), build_services(config, cell), tmp_path)
    assert result.outcome == Outcome.SAFETY_ABORT
    assert result.reason == "device fault in Detect Holes: " + (
        "camera: no frame within 1.0 s (USB link lost)"
    )
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["exit_code"] == 3
    (error,) = summary["behaviour_errors"]
    assert error["behaviour"] == "Detect Holes" and error["exception"] == "DeviceError"
    assert error["device_fault"] is True
    assert "error in Detect Holes: DeviceError: camera: no frame" in format_summary(result)


def test_simulated_context_refuses_a_real_cell() -> None:
    from bt_insert.errors import InputError
    from bt_insert.testing import sim_cell_config

    with (
        pytest.raises(InputError, match=r"cell\.kind"),
        simulated_context(sim_cell_config(cell__kind="real")),
    ):
        pass
