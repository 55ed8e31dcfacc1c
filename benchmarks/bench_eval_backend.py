"""Episodes per second of ``eval e2e`` on the local process pool and on a local Ray instance.

The same episodes (two nuc-backpanel placements, every hole's peg, the realistic preset,
the default scorer) run through :func:`bt_insert.eval.e2e.run_e2e` twice per round: on the
local backend with two spawned worker processes (the baseline: what ``--workers 2`` does)
and on the Ray backend with two actors on a Ray instance that the backend starts here
with two CPUs (its workers at nice 0, as the pool's processes: Ray's default of 15 loses
half the CPU to any other load on a shared machine). Each
figure is the episodes divided by the wall time of the whole ``run_e2e`` call: starting
the workers (processes or actors), every episode, shipping the files back, writing
``results.json`` and the figures. Starting Ray itself (``ray.init``) is timed on its own,
``ray_init_s``: on a cluster it happens once, outside any evaluation. Each round runs
both backends, odd rounds Ray first, and the best round of each is reported (the machine
is shared).

The results of the two backends are checked to be equal, episode for episode.

Last line: ``local_pool_episodes_per_s=... ray_episodes_per_s=... ratio_ray_to_local=...
ray_overhead_pct=... ray_init_s=...``

Run: ``.venv/bin/python benchmarks/bench_eval_backend.py [--rounds N]`` (2 rounds: 5 minutes)
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

from bt_insert.eval.backend import LocalBackend, RayBackend
from bt_insert.eval.e2e import run_e2e

PLACEMENTS = 2
WORKERS = 2


def _timed_run(backend: Any, out: Path) -> tuple[float, dict[str, Any]]:
    start = time.perf_counter()
    results, _ = run_e2e(out, placements=PLACEMENTS, seed=7, progress=False, backend=backend)
    return time.perf_counter() - start, results


def _episodes(results: dict[str, Any]) -> list[dict[str, Any]]:
    return [{k: v for k, v in e.items() if "wall" not in k} for e in results["episodes"]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    start = time.perf_counter()
    on_ray_backend = RayBackend(workers=WORKERS)
    ray_init_s = time.perf_counter() - start
    local_s: list[float] = []
    ray_s: list[float] = []
    n = 0
    with on_ray_backend, tempfile.TemporaryDirectory() as scratch:
        for round_ in range(args.rounds):
            # Odd rounds run Ray first: the machine's load drifts, and neither backend
            # should always get the later slot.
            order = ("local", "ray") if round_ % 2 == 0 else ("ray", "local")
            timed = {
                name: _timed_run(
                    LocalBackend(WORKERS) if name == "local" else on_ray_backend,
                    Path(scratch) / f"{name}{round_}",
                )
                for name in order
            }
            (local_time, local), (ray_time, on_ray) = timed["local"], timed["ray"]
            if _episodes(local) != _episodes(on_ray):
                raise SystemExit("the backends gave different episodes")
            n = local["n_episodes"]
            local_s.append(local_time)
            ray_s.append(ray_time)
            print(
                f"round {round_}: {n} episodes, local pool {local_time:.1f} s, "
                f"ray {ray_time:.1f} s",
                flush=True,
            )
    local_rate = n / min(local_s)
    ray_rate = n / min(ray_s)
    ratio = ray_rate / local_rate
    print(
        f"local_pool_episodes_per_s={local_rate:.3f} ray_episodes_per_s={ray_rate:.3f} "
        f"ratio_ray_to_local={ratio:.3f} ray_overhead_pct={100 * (1 / ratio - 1):.1f} "
        f"ray_init_s={ray_init_s:.1f}"
    )


if __name__ == "__main__":
    main()
