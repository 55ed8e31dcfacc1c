"""CPU seconds of one simulated insertion episode, split by phase.

The five episodes of one nuc-backpanel placement (each hole's peg in turn, the realistic
sensor noise, the default scorer, as ``bt-insert eval e2e`` runs them) run one after the
other in this process, after one warm-up episode of another placement. CPU time is the
process's own (every thread, ``getrusage``), plus that of the programs it starts (the
graphviz ``dot`` renders of the final tree), per episode.

Phases are measured in the thread that runs them (``time.thread_time``), by wrapping:

* ``startup``: building the cell and services (scene, renderer caches, CAN link);
* ``overview`` / ``views``: camera renders, the 1280x720 overview and the view crops
  (with the peg camera's);
* ``detection``: segmentation and localisation of the overview;
* ``scoring``: the scorer's hole and yaw rankings;
* ``control``: the lockstep control cycles (primitives, the simulated arm, contact, the
  F/T sensor and its driver);
* ``ticks``: ticking the tree and logging each tick;
* ``files``: the final renders, overview and summary;
* ``other``: what is left (the worker's queue, job closures, garbage collection).

The baseline, measured in the same run, is the same five episodes *cold*: every cache
that outlives an episode (loaded scenes, ray-cast field caches and their renders) cleared
before each, as when every episode ran in a fresh process.

The real-time factor is the cell's (virtual) seconds of the warm episodes per CPU second
they cost.

Last line: ``cpu_s_per_episode=... cpu_s_per_episode_cold=... ratio=... real_time_factor=...``
followed by the per-phase CPU seconds of the warm episodes.

With ``--baseline REV`` (a git revision, e.g. ``a21589e``) the warm episodes run instead in
two child processes, one importing this tree and one importing ``REV`` (see
``benchmarks/baseline.py``), episode by episode in turns, after a warm-up episode each;
the table gives both sides' median per phase, their ratio and the median of the
per-episode ratios (``paired``: robust to load that shifts between episodes), and the
last line is ``cpu_s_per_episode=... baseline_cpu_s_per_episode=... speedup=...
paired_speedup=... real_time_factor=... baseline_real_time_factor=...`` followed by this
tree's per-phase medians.

Run: ``.venv/bin/python benchmarks/bench_episode.py [--baseline REV]``
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import baseline
import py_trees

from bt_insert import runner
from bt_insert.behaviours import perception as perception_behaviours
from bt_insert.config import Config
from bt_insert.eval.e2e import episode_config, episode_specs
from bt_insert.factory import build_cell
from bt_insert.motion.control_loop import ControlLoop
from bt_insert.scoring.geometric import GeometricScorer
from bt_insert.sim import camera as sim_camera
from bt_insert.sim.field_cache import clear_cache
from bt_insert.sim.scene_file import clear_scene_cache

SCENE = "nuc-backpanel"
PHASES = ("startup", "overview", "views", "detection", "scoring", "control", "ticks", "files")


class PhaseClock:
    """Thread CPU time spent inside wrapped functions, by phase; nested calls count once."""

    def __init__(self) -> None:
        self.spent: dict[str, float] = defaultdict(float)
        self._depth = threading.local()

    def wrap(self, owner: Any, name: str, phase: str | Callable[..., str]) -> None:
        original = getattr(owner, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            if getattr(self._depth, "inside", False):
                return original(*args, **kwargs)
            self._depth.inside = True
            start = time.thread_time()
            try:
                return original(*args, **kwargs)
            finally:
                label = phase if isinstance(phase, str) else phase(*args, **kwargs)
                self.spent[label] += time.thread_time() - start
                self._depth.inside = False

        setattr(owner, name, timed)


def _capture_phase(camera: Any, region: Any = None) -> str:
    return "overview" if region is None else "views"


def instrument(clock: PhaseClock) -> None:
    clock.wrap(runner, "build_context", "startup")
    clock.wrap(sim_camera.SimCamera, "capture", _capture_phase)
    clock.wrap(sim_camera.PegCamera, "capture_cross", "views")
    clock.wrap(sim_camera.PegCamera, "capture_angled", "views")
    clock.wrap(perception_behaviours, "detect_holes", "detection")
    clock.wrap(GeometricScorer, "score_holes", "scoring")
    clock.wrap(GeometricScorer, "score_rotations", "scoring")
    clock.wrap(ControlLoop, "step", "control")
    clock.wrap(py_trees.trees.BehaviourTree, "tick", "ticks")
    clock.wrap(runner, "_finish", "files")


def process_cpu() -> float:
    """CPU seconds of this process (all threads) and of its finished children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@contextlib.contextmanager
def measured(clock: PhaseClock, phases: dict[str, list[float]]) -> Iterator[None]:
    clock.spent.clear()
    start = process_cpu()
    yield
    total = process_cpu() - start
    phases["total"].append(total)
    for phase in PHASES:
        phases[phase].append(clock.spent.get(phase, 0.0))
    phases["other"].append(total - sum(clock.spent.values()))


def run_episode(
    spec: Any, folder: Path, clock: PhaseClock, phases: dict[str, list[float]], cold: bool
) -> None:
    """Runs one episode of the placement, its CPU time and cell time added to ``phases``."""
    config = episode_config(Config(), SCENE, spec, "default")
    if cold:
        clear_scene_cache()
        clear_cache()
    with measured(clock, phases):
        result = runner.run_episode(config, folder / spec.folder, build_cell)
    phases["cell"].append(result.clock_s)
    print(
        f"  {'cold' if cold else 'warm'} {spec.folder}: {result.outcome.name.lower()} in "
        f"{result.ticks} ticks, {result.clock_s:.1f} s cell time, "
        f"{phases['total'][-1]:.2f} s CPU",
        file=sys.stderr,
    )


def run_placement(
    specs: list[Any], folder: Path, clock: PhaseClock, cold: bool
) -> dict[str, list[float]]:
    phases: dict[str, list[float]] = defaultdict(list)
    for spec in specs:
        run_episode(spec, folder, clock, phases, cold)
    return phases


def real_time_factor(phases: dict[str, list[float]]) -> float:
    """Cell seconds per CPU second over the episodes measured."""
    return sum(phases["cell"]) / sum(phases["total"])


def warm_up(folder: Path) -> None:
    """One episode of another placement: imports, compiled kernels and caches are ready."""
    first, *_ = episode_specs(SCENE, 2, 1)
    runner.run_episode(
        episode_config(Config(), SCENE, first, "default"), folder / "warm-up", build_cell
    )


def serve() -> None:
    """Child side of ``--baseline``: after a warm-up, runs the episode whose index each
    line of stdin names and answers with its phases as a JSON line."""
    clock = PhaseClock()
    instrument(clock)
    placement = episode_specs(SCENE, 1, 0)
    with tempfile.TemporaryDirectory() as folder:
        warm_up(Path(folder))
        print("ready", flush=True)
        for line in sys.stdin:
            phases: dict[str, list[float]] = defaultdict(list)
            run_episode(placement[int(line)], Path(folder) / "warm", clock, phases, cold=False)
            print(json.dumps({name: values[0] for name, values in phases.items()}), flush=True)


def _child(tree: Path | None) -> subprocess.Popen[str]:
    child = subprocess.Popen(
        baseline.command(tree, str(Path(__file__).resolve()), "--serve"),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None
    if child.stdout.readline().strip() != "ready":
        raise SystemExit(f"benchmark child for {tree or 'this tree'} failed to start")
    return child


def _ask(child: subprocess.Popen[str], index: int) -> dict[str, float]:
    assert child.stdin is not None and child.stdout is not None
    child.stdin.write(f"{index}\n")
    child.stdin.flush()
    answer: dict[str, float] = json.loads(child.stdout.readline())
    return answer


def paired_ratio(this: list[float], base: list[float]) -> float | None:
    """Median over the episodes of the baseline's time over this tree's, episode by episode.

    The episodes differ tenfold in length, so the median of each side alone may pick
    different episodes when the load shifts; the ratio of each pair, run side by side,
    does not. None when this tree spent no time in every episode.
    """
    ratios = [b / t for t, b in zip(this, base, strict=True) if t > 0]
    return statistics.median(ratios) if ratios else None


def compare(revision: str) -> None:
    """This tree against ``revision``: the warm episodes in turns, medians per phase."""
    count = len(episode_specs(SCENE, 1, 0))
    with baseline.checkout(revision) as tree:
        children = {"this": _child(None), "baseline": _child(tree)}
        phases: dict[str, dict[str, list[float]]] = {side: defaultdict(list) for side in children}
        try:
            for index in range(count):
                # Alternate which side goes first, so neither always runs on a warmer machine.
                order = list(children) if index % 2 == 0 else list(reversed(children))
                for side in order:
                    for name, value in _ask(children[side], index).items():
                        phases[side][name].append(value)
        finally:
            for child in children.values():
                assert child.stdin is not None
                child.stdin.close()
                child.wait()
    this, base = phases["this"], phases["baseline"]
    print(f"{'phase':>10} {'this s':>8} {revision[:10]:>10} {'ratio':>6} {'paired':>6}")
    for phase in ("total", *PHASES, "other"):
        mine, theirs = statistics.median(this[phase]), statistics.median(base[phase])
        ratio = f"{theirs / mine:6.1f}" if mine > 0 else "     -"
        pairs = paired_ratio(this[phase], base[phase])
        paired = f"{pairs:6.2f}" if pairs is not None else "     -"
        print(f"{phase:>10} {mine:8.3f} {theirs:10.3f} {ratio} {paired}")
    per_episode = statistics.median(this["total"])
    per_base = statistics.median(base["total"])
    split = " ".join(f"{p}={statistics.median(this[p]):.3f}" for p in (*PHASES, "other"))
    print(
        f"cpu_s_per_episode={per_episode:.3f} baseline_cpu_s_per_episode={per_base:.3f} "
        f"speedup={per_base / per_episode:.2f} "
        f"paired_speedup={paired_ratio(this['total'], base['total']) or math.nan:.2f} "
        f"real_time_factor={real_time_factor(this):.1f} "
        f"baseline_real_time_factor={real_time_factor(base):.1f} {split}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--baseline", metavar="REV", help="git revision to compare against")
    parser.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        serve()
        return
    if args.baseline:
        compare(args.baseline)
        return
    clock = PhaseClock()
    instrument(clock)
    placement = episode_specs(SCENE, 1, 0)
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        warm_up(out)
        cold = run_placement(placement, out / "cold", clock, cold=True)
        clear_scene_cache()
        clear_cache()
        warm = run_placement(placement, out / "warm", clock, cold=False)
    print(f"{'phase':>10} {'warm s':>8} {'cold s':>8}")
    for phase in ("total", *PHASES, "other"):
        print(
            f"{phase:>10} {statistics.mean(warm[phase]):8.3f} {statistics.mean(cold[phase]):8.3f}"
        )
    per_episode = statistics.mean(warm["total"])
    per_cold = statistics.mean(cold["total"])
    split = " ".join(f"{phase}={statistics.mean(warm[phase]):.3f}" for phase in (*PHASES, "other"))
    print(
        f"cpu_s_per_episode={per_episode:.3f} cpu_s_per_episode_cold={per_cold:.3f} "
        f"ratio={per_episode / per_cold:.2f} real_time_factor={real_time_factor(warm):.1f} {split}"
    )


if __name__ == "__main__":
    main()
