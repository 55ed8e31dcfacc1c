"""Builds the configured scorer; heavy dependencies are imported only when chosen.

A local model is loaded once per process and shared by every scorer built on it after:
an evaluation builds the scorer for every episode, and loading a 7B checkpoint takes far
longer than an episode.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

from bt_insert.config import ScoringConfig
from bt_insert.scoring.answer import Scorer
from bt_insert.scoring.geometric import GeometricScorer

if TYPE_CHECKING:
    from bt_insert.scoring.vlm import LocalVLM


@functools.lru_cache(maxsize=2)
def _local_vlm(model_path: str, device: str, dtype: str) -> LocalVLM:
    from bt_insert.scoring.vlm import LocalVLM

    return LocalVLM.from_pretrained(model_path, device=device, dtype=dtype)


def clear_model_cache() -> None:
    """Forgets the loaded models, so the next scorer loads its model from disk again."""
    _local_vlm.cache_clear()


def build_scorer(config: ScoringConfig) -> Scorer:
    """Creates the scorer named by ``config.scorer``.

    ``default`` needs no weights; ``vlm``, ``feature`` and ``name`` use the local model in
    ``config.vlm``, loaded on first use and kept for the process (keyed by its path,
    device and dtype); ``remote`` talks to the server in ``config.remote``; ``surrogate``
    wraps the scorer named by ``config.surrogate.inner`` and injects its errors. The prompt variant
    applies to ``vlm``, ``remote`` and ``feature``; ``name`` always shows both views.

    Args:
        config: The scoring section.

    Returns:
        The scorer.

    Raises:
        InputError: If the model is not available locally or a setting is invalid.
    """
    if config.scorer == "surrogate":
        from bt_insert.scoring.surrogate import SurrogateScorer

        surrogate = config.surrogate
        return SurrogateScorer(
            build_scorer(config.model_copy(update={"scorer": surrogate.inner})),
            identification_accuracy=surrogate.identification_accuracy,
            yaw_flip_rate=surrogate.yaw_flip_rate,
            seed=surrogate.seed,
        )
    if config.scorer == "default":
        geometric = config.geometric
        return GeometricScorer(
            grid_mm=geometric.grid_mm,
            yes_threshold=geometric.yes_threshold,
            temperature=geometric.temperature,
            peg_mirror=geometric.peg_mirror,
            max_rotation_error_deg=geometric.max_rotation_error_deg,
            collision_tolerance_mm=geometric.collision_tolerance_mm,
        )
    if config.scorer == "remote":
        from bt_insert.scoring.remote import RemoteScorer

        remote = config.remote
        return RemoteScorer(
            url=remote.url,
            model=remote.model,
            api_key_env=remote.api_key_env,
            timeout_s=remote.timeout_s,
            retries=remote.retries,
            verify_tls=remote.verify_tls,
            top_logprobs=remote.top_logprobs,
            allow_insecure_http=remote.allow_insecure_http,
            variant=config.variant,
        )
    vlm = _local_vlm(config.vlm.model_path, config.vlm.device, config.vlm.dtype)
    if config.scorer == "feature":
        from bt_insert.scoring.baselines import FeatureScorer

        return FeatureScorer(vlm, variant=config.variant)
    if config.scorer == "name":
        from bt_insert.scoring.baselines import NameScorer

        return NameScorer(vlm)
    from bt_insert.scoring.vlm import TransformersScorer

    return TransformersScorer(vlm, variant=config.variant, max_batch=config.vlm.max_batch)
