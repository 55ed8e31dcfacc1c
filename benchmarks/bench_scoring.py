"""Benchmark of the VLM scorer's inference strategies on the tiny random LLaVA-OneVision.

For M = 1, 2, 4, 8 candidate holes plus the 4 yaw rotations of the first hole, one peg is
scored three ways, side by side in this run:

* naive: one ``generate()`` call per query (every query encodes all its images and
  prefills its whole prompt);
* batched: all candidates in one forward pass, full prompts;
* prefix: batched, with the peg prefix prefilled once and its cache copied per candidate
  (and reused for the rotations).

Prints images encoded, tokens prefilled and wall time per strategy, the ratios against
the naive baseline, and last the line
``speedup_m4=... images_encoded_m4=... tokens_prefilled_ratio_m4=...`` where the speedup
and the token ratio are naive over prefix at M = 4, and images_encoded_m4 is the prefix
strategy's count.

Run: ``.venv/bin/python benchmarks/bench_scoring.py``
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from scoring_shapes import hole_view, pair, peg_view, rotated
from tiny_vlm import build_tiny_llava_onevision

from bt_insert.scoring.vlm import TransformersScorer
from bt_insert.views import ViewPair

STRATEGIES = {"naive": "generate", "batched": "batched", "prefix": "prefix_cache"}
SHAPES = ["usb_a", "hdmi", "usb_c", "rj45", "dc", "notched"]
REPEATS = 5


def run_once(
    scorer: TransformersScorer,
    strategy: str,
    peg: ViewPair,
    holes: list[ViewPair],
    rotations: list[ViewPair],
) -> tuple[float, int, int, torch.Tensor]:
    scorer.clear_cache()
    scorer.vlm.stats.reset()
    start = time.perf_counter()
    hole_p = scorer.next_token_probabilities(peg, holes, strategy)  # type: ignore[arg-type]
    rotation_p = scorer.next_token_probabilities(peg, rotations, strategy)  # type: ignore[arg-type]
    elapsed = time.perf_counter() - start
    stats = scorer.vlm.stats
    return elapsed, stats.images_encoded, stats.tokens_prefilled, torch.cat([hole_p, rotation_p])


def main() -> None:
    torch.set_num_threads(1)  # steadier timings on a shared machine; same for every strategy
    with tempfile.TemporaryDirectory() as folder:
        model = build_tiny_llava_onevision(Path(folder) / "tiny")
        scorer = TransformersScorer.from_pretrained(model, device="cpu", max_batch=8)
    peg = pair(peg_view("usb_a"), seed=100)
    print(f"tiny LLaVA-OneVision: {len(scorer.query_ids)} prompt tokens, prefix {scorer.split}")
    header = ("M", "strategy", "images", "tokens", "time ms", "speedup", "tok ratio")
    widths = (2, 8, 7, 7, 8, 8, 9)
    print(" ".join(f"{title:>{width}}" for title, width in zip(header, widths, strict=True)))
    summary: dict[str, float] = {}
    for m in (1, 2, 4, 8):
        holes = [
            pair(hole_view(SHAPES[i % len(SHAPES)], angle_deg=7.0 * i), seed=i) for i in range(m)
        ]
        rotations = [ViewPair(rotated(holes[0].cross, k), holes[0].angled) for k in range(4)]
        times: dict[str, list[float]] = {name: [] for name in STRATEGIES}
        counts: dict[str, tuple[int, int]] = {}
        outputs: dict[str, torch.Tensor] = {}
        for strategy in STRATEGIES.values():
            run_once(scorer, strategy, peg, holes, rotations)  # warm-up
        for _ in range(REPEATS):
            for name, strategy in STRATEGIES.items():  # interleaved: load changes hit all alike
                elapsed, images, tokens, probabilities = run_once(
                    scorer, strategy, peg, holes, rotations
                )
                times[name].append(elapsed)
                counts[name] = (images, tokens)
                outputs[name] = probabilities
        for name in STRATEGIES:
            difference = (outputs[name] - outputs["naive"]).abs().max().item()
            if difference > 1e-5:
                raise SystemExit(f"{name} disagrees with naive generate() by {difference:.2e}")
        naive_time = statistics.median(times["naive"])
        naive_tokens = counts["naive"][1]
        for name in STRATEGIES:
            median = statistics.median(times[name])
            images, tokens = counts[name]
            print(
                f"{m:>2} {name:>8} {images:>7} {tokens:>7} {1000 * median:>8.1f} "
                f"{naive_time / median:>8.2f} {naive_tokens / tokens:>9.2f}"
            )
        if m == 4:
            summary = {
                "speedup_m4": naive_time / statistics.median(times["prefix"]),
                "images_encoded_m4": counts["prefix"][0],
                "tokens_prefilled_ratio_m4": naive_tokens / counts["prefix"][1],
            }
    print("probabilities of every strategy agree with naive generate() within 1e-5")
    print(
        f"speedup_m4={summary['speedup_m4']:.2f} "
        f"images_encoded_m4={summary['images_encoded_m4']:.0f} "
        f"tokens_prefilled_ratio_m4={summary['tokens_prefilled_ratio_m4']:.2f}"
    )


if __name__ == "__main__":
    main()
