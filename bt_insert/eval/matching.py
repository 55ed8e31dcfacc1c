"""The matching benchmark (the paper's Tables I and II): which hole does each peg mate?

For every category of a dataset (:mod:`bt_insert.eval.dataset`), each peg is scored against
every hole of its category, one hole per query, and the holes are ranked by the paper's
rule (Yes by descending probability, then No by ascending). A peg counts as a top-k hit
when its mating hole is among the first k. The "no probability" ablation instead matches
only when exactly one hole gets Yes, and then only that hole.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from tqdm import tqdm

from bt_insert.config import SCORERS, ScoringConfig
from bt_insert.errors import InputError
from bt_insert.eval.dataset import Category, MatchingDataset, load_dataset
from bt_insert.output_dir import prepare_dir, write_text
from bt_insert.scoring.answer import Answer, Scorer
from bt_insert.scoring.ranking import rank, rank_without_probability

RankingRule = Literal["probability", "exactly-one-yes"]
PROMPT_VARIANTS = ("two", "cross", "angled", "three")
VARIANTS = (*PROMPT_VARIANTS, "name", "noprob", "feature")
"""``--variant`` values: the prompt variants, the paper's two baselines and the ranking ablation."""


def rank_of(ranking: Sequence[int], truth: int) -> int | None:
    """Position (0 = first) of the true candidate in a ranking.

    Args:
        ranking: Candidate indices, best first (possibly only some of them).
        truth: Index of the correct candidate.

    Returns:
        Its position, or None when the ranking does not contain it.
    """
    for position, index in enumerate(ranking):
        if index == truth:
            return position
    return None


def top_k_hits(rankings: Sequence[Sequence[int]], truths: Sequence[int], k: int) -> int:
    """Number of queries whose correct candidate is among the first ``k`` of the ranking.

    Args:
        rankings: One ranking per query, best first.
        truths: Correct candidate of each query.
        k: How many leading candidates count (>= 1).

    Returns:
        The hit count.

    Raises:
        ValueError: If the lengths differ or ``k`` is below 1.
    """
    if len(rankings) != len(truths):
        raise ValueError(f"top_k_hits: {len(rankings)} rankings but {len(truths)} truths")
    if k < 1:
        raise ValueError(f"top_k_hits: k must be >= 1, got {k}")
    hits = 0
    for ranking, truth in zip(rankings, truths, strict=True):
        position = rank_of(ranking, truth)
        hits += position is not None and position < k
    return hits


def ranking_for(answers: Sequence[Answer], rule: RankingRule) -> list[int]:
    """Ranks the candidates of one query by a rule.

    Args:
        answers: One answer per candidate.
        rule: ``probability`` (the paper's rule) or ``exactly-one-yes`` (the ablation).

    Returns:
        Candidate indices, best first; the ablation gives at most one.
    """
    return rank(answers) if rule == "probability" else rank_without_probability(answers)


@dataclass(frozen=True)
class CategoryResult:
    """Answers and rankings of every peg of one category.

    Attributes:
        name: Category name.
        hole_names: Holes in scoring order (answer columns).
        peg_names: Pegs in evaluation order (answer rows).
        truths: Index of the mating hole of each peg.
        answers: ``answers[i][j]``: the scorer's answer for peg ``i`` and hole ``j``.
        rankings: Ranking of the holes for each peg, best first.
    """

    name: str
    hole_names: list[str]
    peg_names: list[str]
    truths: list[int]
    answers: list[list[Answer]]
    rankings: list[list[int]]

    @property
    def n(self) -> int:
        """Number of pegs (queries)."""
        return len(self.peg_names)

    def top_k(self, k: int) -> int:
        """Pegs whose mating hole is among the first ``k``.

        Args:
            k: Number of leading holes that count.

        Returns:
            The hit count.
        """
        return top_k_hits(self.rankings, self.truths, k)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary: counts and every answer."""
        pegs = []
        for i, peg in enumerate(self.peg_names):
            pegs.append(
                {
                    "peg": peg,
                    "truth": self.hole_names[self.truths[i]],
                    "rank_of_truth": rank_of(self.rankings[i], self.truths[i]),
                    "ranking": [self.hole_names[j] for j in self.rankings[i]],
                    "answers": [
                        {"hole": hole, "yes": a.yes, "probability": round(a.probability, 6)}
                        for hole, a in zip(self.hole_names, self.answers[i], strict=True)
                    ],
                }
            )
        return {
            "n": self.n,
            "top1": self.top_k(1),
            "top3": self.top_k(3),
            "holes": self.hole_names,
            "pegs": pegs,
        }


@dataclass(frozen=True)
class MatchingReport:
    """The result of one matching run.

    Attributes:
        dataset: Dataset name.
        scorer: Scorer name (``--scorer``).
        variant: ``--variant``.
        rule: Ranking rule used.
        categories: One result per category.
    """

    dataset: str
    scorer: str
    variant: str
    rule: RankingRule
    categories: list[CategoryResult]

    @property
    def method(self) -> str:
        """Row label of the tables: scorer and variant."""
        return f"{self.scorer} {self.variant}"

    def table_rows(self) -> list[dict[str, str]]:
        """The Table I/II rows: top-1 (and top-3 unless the rule has no ranking) as k/n.

        Returns:
            Rows mapping ``method`` and each category name to a cell.
        """
        rows = [
            {
                "method": f"{self.method} top-1",
                **{c.name: f"{c.top_k(1)}/{c.n}" for c in self.categories},
            }
        ]
        if self.rule == "probability":
            rows.append(
                {
                    "method": f"{self.method} top-3",
                    **{c.name: f"{c.top_k(3)}/{c.n}" for c in self.categories},
                }
            )
        return rows

    def format_table(self) -> str:
        """The table as aligned text, a header with ``category (n)`` columns.

        Returns:
            The lines joined by newlines.
        """
        header = ["method", *(f"{c.name} ({c.n})" for c in self.categories)]
        body = [
            [row["method"], *(row[c.name] for c in self.categories)] for row in self.table_rows()
        ]
        widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
        lines = [
            "  ".join(cell.ljust(width) for cell, width in zip(r, widths, strict=True))
            for r in [header, *body]
        ]
        return "\n".join(line.rstrip() for line in lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary of the whole run."""
        return {
            "dataset": self.dataset,
            "scorer": self.scorer,
            "variant": self.variant,
            "ranking": self.rule,
            "table": self.table_rows(),
            "categories": {c.name: c.to_dict() for c in self.categories},
        }


def scoring_setup(
    scorer: str, variant: str, base: ScoringConfig | None = None
) -> tuple[ScoringConfig, RankingRule]:
    """The scoring configuration and ranking rule of a ``--scorer``/``--variant`` pair.

    Prompt variants set ``scoring.variant``; ``feature`` and ``name`` select the paper's
    baselines, which run on the local model; ``noprob`` keeps the scorer and changes the
    ranking rule.

    Args:
        scorer: ``default``, ``vlm`` or ``remote``.
        variant: One of :data:`VARIANTS`.
        base: Scoring section to start from (model paths etc.); defaults when None.

    Returns:
        ``(scoring_config, rule)``.

    Raises:
        InputError: For unknown values, or a variant the chosen scorer cannot run.
    """
    if scorer not in SCORERS:
        raise InputError(
            f"--scorer: unknown scorer {scorer!r}, expected one of {', '.join(SCORERS)}"
        )
    if variant not in VARIANTS:
        raise InputError(
            f"--variant: unknown variant {variant!r}, expected one of {', '.join(VARIANTS)}"
        )
    base = base or ScoringConfig()
    rule: RankingRule = "exactly-one-yes" if variant == "noprob" else "probability"
    if scorer == "default" and variant not in ("two", "noprob"):
        raise InputError(
            f"--variant {variant} needs a vision-language model (--scorer vlm or remote): "
            "the default geometric scorer has no prompt and compares cross-sections only; "
            "with it use two or noprob"
        )
    if variant in ("feature", "name"):
        if scorer != "vlm":
            raise InputError(
                f"--variant {variant} is a baseline on the local model's weights: use --scorer vlm"
            )
        return base.model_copy(update={"scorer": variant, "variant": "two"}), rule
    prompt = variant if variant in PROMPT_VARIANTS else "two"
    return base.model_copy(update={"scorer": scorer, "variant": prompt}), rule


def evaluate_category(
    category: Category, scorer: Scorer, rule: RankingRule, bar: tqdm | None = None
) -> CategoryResult:
    """Scores every peg of a category against all of its holes.

    Args:
        category: The category.
        scorer: The scorer.
        rule: Ranking rule.
        bar: Progress bar advanced once per peg.

    Returns:
        The category's answers and rankings.
    """
    hole_names = category.hole_names
    holes = [category.holes[name] for name in hole_names]
    answers, rankings, truths = [], [], []
    for peg in category.peg_names:
        row = scorer.score_holes(category.pegs[peg], holes)
        if len(row) != len(holes):
            raise InputError(
                f"scorer {scorer.name!r} gave {len(row)} answers for {len(holes)} holes"
            )
        answers.append(list(row))
        rankings.append(ranking_for(row, rule))
        truths.append(hole_names.index(category.pairs[peg]))
        if bar is not None:
            bar.update(1)
    return CategoryResult(category.name, hole_names, category.peg_names, truths, answers, rankings)


def evaluate_matching(
    dataset: MatchingDataset,
    scorer: Scorer,
    *,
    scorer_name: str,
    variant: str,
    rule: RankingRule = "probability",
    progress: bool = True,
) -> MatchingReport:
    """Runs the matching benchmark on every category of a dataset.

    Args:
        dataset: The dataset.
        scorer: The scorer.
        scorer_name: Label of the scorer in the report.
        variant: Label of the variant in the report.
        rule: Ranking rule.
        progress: Show a progress bar on stderr.

    Returns:
        The report.
    """
    total = sum(len(c.pegs) for c in dataset.categories)
    results = []
    with tqdm(
        total=total, desc="matching", unit="peg", file=sys.stderr, disable=not progress
    ) as bar:
        for category in dataset.categories:
            bar.set_postfix_str(category.name)
            results.append(evaluate_category(category, scorer, rule, bar))
    return MatchingReport(dataset.name, scorer_name, variant, rule, results)


def run_matching(
    dataset_path: str | Path,
    *,
    scorer: str = "default",
    variant: str = "two",
    out_dir: str | Path | None = None,
    scoring: ScoringConfig | None = None,
    progress: bool = True,
) -> tuple[MatchingReport, dict[str, Path]]:
    """The ``bt-insert eval matching`` command: evaluate, then write results and figures.

    Args:
        dataset_path: Dataset folder.
        scorer: ``default``, ``vlm`` or ``remote``.
        variant: One of :data:`VARIANTS`.
        out_dir: Folder for ``results.json`` and ``confusion_<category>.png``; nothing is
            written when None.
        scoring: Scoring section to start from (model path, server URL).
        progress: Show a progress bar on stderr.

    Returns:
        The report and the files written by role.

    Raises:
        InputError: For a bad dataset, scorer or variant.
    """
    from bt_insert.scoring.factory import build_scorer

    config, rule = scoring_setup(scorer, variant, scoring)
    dataset = load_dataset(dataset_path)
    # Checked before the scorer runs for minutes: a bad --out fails at once.
    out = None if out_dir is None else prepare_dir(Path(out_dir), role="--out")
    report = evaluate_matching(
        dataset,
        build_scorer(config),
        scorer_name=scorer,
        variant=variant,
        rule=rule,
        progress=progress,
    )
    files: dict[str, Path] = {}
    if out is not None:
        from bt_insert.eval.figures import plot_confusion

        results = write_text(out / "results.json", json.dumps(report.to_dict(), indent=2))
        files["results"] = results
        for category in report.categories:
            files[f"confusion_{category.name}"] = plot_confusion(
                category, out / f"confusion_{category.name}.png"
            )
    return report, files
