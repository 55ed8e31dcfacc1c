"""Figures of the evaluations, drawn with matplotlib's Agg canvas (no display needed).

Figures are built on :class:`matplotlib.figure.Figure` directly rather than through
``pyplot``, so no global backend state is touched and nothing needs closing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch, Rectangle

from bt_insert.scoring.answer import Answer

RANK_COLOURS = ("#1b7837", "#7fbf7b", "#d9f0d3")
"""Cell shading of the top-1, top-2 and top-3 holes of a peg's ranking."""
FIRST_COLOUR = "#4393c3"
RETRY_COLOUR = "#f4a582"


class ConfusionTable(Protocol):
    """What the confusion figure reads (:class:`bt_insert.eval.matching.CategoryResult`)."""

    @property
    def name(self) -> str:
        """Category name."""
        ...

    @property
    def hole_names(self) -> list[str]:
        """Holes, one column each."""
        ...

    @property
    def peg_names(self) -> list[str]:
        """Pegs, one row each."""
        ...

    @property
    def truths(self) -> list[int]:
        """Column of each peg's mating hole."""
        ...

    @property
    def answers(self) -> list[list[Answer]]:
        """``answers[i][j]`` for peg ``i`` and hole ``j``."""
        ...

    @property
    def rankings(self) -> list[list[int]]:
        """Each peg's hole ranking, best first."""
        ...

    @property
    def n(self) -> int:
        """Number of pegs."""
        ...

    def top_k(self, k: int) -> int:
        """Pegs whose mating hole is among the first ``k``."""
        ...


def plot_confusion(result: ConfusionTable, path: Path, title: str | None = None) -> Path:
    """The paper-style confusion matrix: pegs by holes, the answer in every cell.

    Each cell shows ``Y`` or ``N`` with the answer's probability; the peg's top-1, top-2 and
    top-3 holes are shaded dark to light; the mating hole's cell is outlined.

    Args:
        result: Answers and rankings of one category.
        path: PNG file to write.
        title: Figure title; the category with its top-1 and top-3 counts when None.

    Returns:
        ``path``.
    """
    n_pegs, n_holes = len(result.peg_names), len(result.hole_names)
    cell = 0.62 if n_holes > 10 else 0.8
    figure = Figure(figsize=(1.8 + cell * n_holes, 1.8 + cell * n_pegs), dpi=120)
    axes = figure.add_subplot()
    font = 6.5 if n_holes > 10 else 8.0
    for i in range(n_pegs):
        for j in range(n_holes):
            position = result.rankings[i].index(j) if j in result.rankings[i] else None
            shade = (
                RANK_COLOURS[position]
                if position is not None and position < len(RANK_COLOURS)
                else "white"
            )
            axes.add_patch(
                Rectangle((j, i), 1, 1, facecolor=shade, edgecolor="#bbbbbb", linewidth=0.5)
            )
            answer = result.answers[i][j]
            text_colour = "white" if position == 0 else "black"
            axes.text(
                j + 0.5,
                i + 0.5,
                f"{'Y' if answer.yes else 'N'}\n{answer.probability:.2f}",
                ha="center",
                va="center",
                fontsize=font,
                color=text_colour,
            )
        truth = result.truths[i]
        axes.add_patch(Rectangle((truth, i), 1, 1, fill=False, edgecolor="#b2182b", linewidth=1.6))
    axes.set_xlim(0, n_holes)
    axes.set_ylim(n_pegs, 0)
    axes.set_aspect("equal")
    axes.set_xticks([j + 0.5 for j in range(n_holes)])
    axes.set_xticklabels(result.hole_names, rotation=60, ha="left", fontsize=font + 0.5)
    axes.xaxis.tick_top()
    axes.set_yticks([i + 0.5 for i in range(n_pegs)])
    axes.set_yticklabels(result.peg_names, fontsize=font + 0.5)
    axes.set_xlabel("hole")
    axes.set_ylabel("peg")
    axes.tick_params(length=0)
    legend = [Patch(facecolor=c, label=f"top-{k}") for k, c in enumerate(RANK_COLOURS, start=1)]
    legend.append(Patch(facecolor="white", edgecolor="#b2182b", label="mating hole"))
    axes.legend(
        handles=legend,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=font + 0.5,
        frameon=False,
    )
    heading = (
        title
        or f"{result.name}: top-1 {result.top_k(1)}/{result.n}, top-3 {result.top_k(3)}/{result.n}"
    )
    figure.suptitle(heading, fontsize=font + 3)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    return path


def plot_success_by_connector(
    first_attempt: Mapping[str, int],
    with_retries: Mapping[str, int],
    totals: Mapping[str, int],
    path: Path,
) -> Path:
    """The paper-style bar chart: successes per connector, first attempt and with retries.

    Args:
        first_attempt: Insertions on the first attempt, by connector.
        with_retries: Insertions after the retries, by connector.
        totals: Episodes per connector.
        path: PNG file to write.

    Returns:
        ``path``.
    """
    names = list(totals)
    figure = Figure(figsize=(1.6 + 1.1 * len(names), 3.6), dpi=120)
    axes = figure.add_subplot()
    x = range(len(names))
    width = 0.38
    first = [first_attempt.get(name, 0) for name in names]
    retries = [with_retries.get(name, 0) for name in names]
    bars_first = axes.bar(
        [i - width / 2 for i in x], first, width, label="first attempt", color=FIRST_COLOUR
    )
    bars_retry = axes.bar(
        [i + width / 2 for i in x], retries, width, label="with retries", color=RETRY_COLOUR
    )
    for bars in (bars_first, bars_retry):
        axes.bar_label(bars, fontsize=8)
    axes.set_xticks(list(x))
    axes.set_xticklabels(names)
    top = max(totals.values(), default=1)
    axes.set_ylim(0, top * 1.18)
    axes.set_ylabel(
        f"successful insertions (of {top})"
        if len(set(totals.values())) == 1
        else "successful insertions"
    )
    total_first, total_retry, total = sum(first), sum(retries), sum(totals.values())
    axes.set_title(
        f"first attempt {total_first}/{total} ({100 * total_first / max(total, 1):.1f} %), "
        f"with retries {total_retry}/{total} ({100 * total_retry / max(total, 1):.1f} %)",
        fontsize=9,
    )
    axes.legend(fontsize=8, loc="lower right")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    return path


def plot_failure_breakdown(
    breakdown: Mapping[str, Mapping[str, int]], causes: Sequence[str], path: Path
) -> Path:
    """Grouped bars of failure causes, one group per cause and one bar per series.

    Args:
        breakdown: Series name (``first attempt``, ``after retries``) to counts by cause.
        causes: Causes in display order.
        path: PNG file to write.

    Returns:
        ``path``.
    """
    series = list(breakdown)
    figure = Figure(figsize=(1.6 + 1.2 * len(causes), 3.4), dpi=120)
    axes = figure.add_subplot()
    width = 0.8 / max(len(series), 1)
    colours = (FIRST_COLOUR, RETRY_COLOUR, "#92c5de", "#d6604d")
    for s, name in enumerate(series):
        offsets = [i - 0.4 + width * (s + 0.5) for i in range(len(causes))]
        counts = [breakdown[name].get(cause, 0) for cause in causes]
        bars = axes.bar(offsets, counts, width, label=name, color=colours[s % len(colours)])
        axes.bar_label(bars, fontsize=8)
    axes.set_xticks(list(range(len(causes))))
    axes.set_xticklabels(list(causes))
    highest = max((max(c.values(), default=0) for c in breakdown.values()), default=0)
    axes.set_ylim(0, max(1, highest) * 1.2)
    axes.set_ylabel("failures")
    axes.set_title("failure causes", fontsize=9)
    axes.legend(fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    return path


def plot_error_budget(samples: Mapping[str, Sequence[float]], path: Path) -> Path:
    """Histograms of the error budget: one panel per quantity, its median and p95 marked.

    Args:
        samples: Quantity name (``localisation_error_mm``) to its values over the episodes;
            quantities without values are drawn as empty panels saying so.
        path: PNG file to write.

    Returns:
        ``path``.
    """
    names = list(samples)
    columns = 3
    rows = max(1, -(-len(names) // columns))
    figure = Figure(figsize=(3.4 * columns, 2.5 * rows), dpi=110)
    for k, name in enumerate(names):
        axes = figure.add_subplot(rows, columns, k + 1)
        values = np.asarray(samples[name], dtype=float)
        axes.set_title(name, fontsize=8)
        axes.tick_params(labelsize=7)
        if values.size == 0:
            axes.text(0.5, 0.5, "not measured", ha="center", va="center", fontsize=8)
            axes.set_xticks([])
            axes.set_yticks([])
            continue
        axes.hist(values, bins=min(20, max(5, values.size // 3)), color=FIRST_COLOUR)
        for q, style in ((50, "-"), (95, "--")):
            axes.axvline(float(np.percentile(values, q)), color=RETRY_COLOUR, linestyle=style)
        axes.set_xlabel(
            f"median {np.median(values):.2f}, p95 {np.percentile(values, 95):.2f}, "
            f"max {values.max():.2f} (n={values.size})",
            fontsize=7,
        )
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    return path


CAUSE_COLOURS = (
    "#762a83",
    "#d6604d",
    "#f4a582",
    "#fddbc7",
    "#92c5de",
    "#4393c3",
    "#b2182b",
    "#bababa",
    "#404040",
)
"""One colour per failure cause, in :data:`bt_insert.eval.e2e.CAUSES` order."""


def plot_failure_stacks(
    breakdown: Mapping[str, Mapping[str, int]], causes: Sequence[str], path: Path
) -> Path:
    """One stacked bar of failure causes per series (the paper's failure-breakdown figure).

    Args:
        breakdown: Series label (a sweep cell and retry depth) to counts by cause.
        causes: Causes in stacking order.
        path: PNG file to write.

    Returns:
        ``path``.
    """
    labels = list(breakdown)
    figure = Figure(figsize=(2.5 + 0.35 * max(len(labels), 4), 4.6), dpi=110)
    axes = figure.add_subplot()
    bottom = np.zeros(len(labels))
    for c, cause in enumerate(causes):
        counts = np.array([breakdown[label].get(cause, 0) for label in labels], dtype=float)
        if counts.any():
            axes.bar(
                range(len(labels)),
                counts,
                0.8,
                bottom=bottom,
                label=cause,
                color=CAUSE_COLOURS[c % len(CAUSE_COLOURS)],
            )
        bottom += counts
    axes.set_xticks(list(range(len(labels))))
    axes.set_xticklabels(labels, rotation=70, ha="right", fontsize=6)
    axes.set_ylim(0, max(1.0, float(bottom.max(initial=0.0))) * 1.15)
    axes.set_ylabel("failed episodes")
    axes.set_title("failure causes (first attempt and after retries)", fontsize=9)
    axes.legend(fontsize=7, ncols=3)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    return path


def plot_sweep(results: Mapping[str, Any], path: Path) -> Path:
    """Success against identification accuracy: one panel per yaw-flip rate.

    In each panel, one colour per retry depth ``(N_ID, N_SE2)``: the measured success with
    retries (solid, markers) and the independent-failure model's prediction (dashed); in
    black the first attempt, measured (solid, the mean over the depths, which do not
    change it) and modelled (dashed); stars mark the paper's 33/60 and 53/60 at its
    accuracy.

    Args:
        results: A sweep's ``results.json`` content.
        path: PNG file to write.

    Returns:
        ``path``.
    """
    cells = list(results["cells"])
    flips = sorted({c["scoring.surrogate.yaw_flip_rate"] for c in cells})
    depths = sorted({(c["insertion.n_id"], c["insertion.n_se2"]) for c in cells})
    figure = Figure(figsize=(1.0 + 4.4 * max(len(flips), 1), 4.2), dpi=110)
    colours = [
        "#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02",
        "#a6761d", "#1f78b4", "#b15928", "#6a3d9a", "#33a02c", "#fb9a99",
    ]  # fmt: skip
    paper = results["paper"]
    for p, flip in enumerate(flips or [0.0]):
        axes = figure.add_subplot(1, max(len(flips), 1), p + 1)
        panel = [c for c in cells if c["scoring.surrogate.yaw_flip_rate"] == flip]
        firsts: dict[float, list[tuple[float, float | None]]] = {}
        for d, depth in enumerate(depths):
            line = sorted(
                (c for c in panel if (c["insertion.n_id"], c["insertion.n_se2"]) == depth),
                key=lambda c: c["scoring.surrogate.identification_accuracy"],
            )
            if not line:
                continue
            x = [c["scoring.surrogate.identification_accuracy"] for c in line]
            colour = colours[d % len(colours)]
            axes.plot(
                x,
                [c["with_retries_rate"] for c in line],
                "-o",
                color=colour,
                markersize=3,
                label=f"N_ID={depth[0]}, N_SE2={depth[1]}",
            )
            model = [c["independent_model"]["with_retries_rate"] for c in line]
            axes.plot(x, [np.nan if m is None else m for m in model], "--", color=colour)
            for c in line:
                firsts.setdefault(c["scoring.surrogate.identification_accuracy"], []).append(
                    (c["first_attempt_rate"], c["independent_model"]["first_attempt_rate"])
                )
        xs = sorted(firsts)
        axes.plot(
            xs,
            [float(np.mean([m for m, _ in firsts[x]])) for x in xs],
            "-s",
            color="black",
            markersize=3,
            label="first attempt",
        )
        axes.plot(
            xs,
            [float(np.mean([np.nan if m is None else m for _, m in firsts[x]])) for x in xs],
            "--",
            color="black",
            label="independent-failure model (dashed)",
        )
        accuracy = paper["identification_accuracy"]
        for (k, n), label in (
            (paper["first_attempt"], "paper, first attempt"),
            (paper["with_retries"], "paper, N_ID = N_SE2 = 2"),
        ):
            axes.plot([accuracy], [k / n], "*", markersize=11, label=f"{label} ({k}/{n})")
        axes.set_xlabel("surrogate identification accuracy")
        axes.set_ylabel("end-to-end success")
        axes.set_ylim(0, 1.05)
        axes.set_title(f"yaw-flip rate {flip:.2f}", fontsize=9)
        axes.grid(alpha=0.3)
        axes.legend(fontsize=6, loc="best")
    figure.suptitle(
        f"retry study, {results['scene']}, {results['placements']} placements, "
        f"preset {results['preset']}, yaw candidates {results['yaw_candidates']}",
        fontsize=9,
    )
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    return path
