"""The transformers scorer and the paper baselines on a tiny random LLaVA-OneVision."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from scoring_shapes import hole_view, pair, peg_view, rotated

from bt_insert.config import ScoringConfig
from bt_insert.errors import InputError
from bt_insert.scoring.factory import build_scorer
from bt_insert.scoring.prompt import layout
from bt_insert.views import ViewPair

# torch and transformers are imported where they are used: at the top of this file they
# cost every pytest process that collects it several seconds, whether it runs these or not.
if TYPE_CHECKING:
    from bt_insert.scoring.vlm import LocalVLM


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread() -> Iterator[None]:
    import torch

    # The tiny model's matrices are small: on a shared two-core machine extra threads only
    # contend (twenty times slower under load).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tiny_vlm import build_tiny_llava_onevision

    return build_tiny_llava_onevision(tmp_path_factory.mktemp("tiny_llava_onevision"))


@pytest.fixture(scope="module")
def vlm(model_dir: Path) -> LocalVLM:
    from bt_insert.scoring.vlm import LocalVLM

    return LocalVLM.from_pretrained(model_dir, device="cpu")


@pytest.fixture(scope="module")
def peg() -> ViewPair:
    return pair(peg_view("usb_a"), seed=100)


@pytest.fixture(scope="module")
def holes() -> list[ViewPair]:
    return [pair(hole_view(name), seed=i) for i, name in enumerate(["usb_a", "hdmi", "dc"])]


def _image_runs(ids: list[int], image_id: int) -> list[tuple[int, int]]:
    runs: list[tuple[int, int]] = []
    for index, token in enumerate(ids):
        if token != image_id:
            continue
        if runs and runs[-1][0] + runs[-1][1] == index:
            runs[-1] = (runs[-1][0], runs[-1][1] + 1)
        else:
            runs.append((index, 1))
    return runs


@pytest.mark.parametrize("variant", ["two", "cross", "angled", "three"])
def test_prompt_interleaves_images_with_their_sentences(vlm: LocalVLM, variant: str) -> None:
    from tiny_vlm import TOKENS_PER_IMAGE

    from bt_insert.scoring.vlm import TransformersScorer

    scorer = TransformersScorer(vlm, variant=variant)  # type: ignore[arg-type]
    prompt = layout(variant)  # type: ignore[arg-type]
    runs = _image_runs(scorer.query_ids, vlm.image_token_id)
    assert len(runs) == 2 * prompt.images_per_object
    assert all(length == TOKENS_PER_IMAGE + 1 for _, length in runs)  # features + newline
    # The text after each image run starts with that image's sentence, in order.
    ends = [start + length for start, length in runs]
    starts = [start for start, _ in runs[1:]] + [len(scorer.query_ids)]
    for sentence, begin, end in zip(prompt.sentences, ends, starts, strict=True):
        assert vlm.tokenizer.decode(scorer.query_ids[begin:end]).strip().startswith(sentence)
    tail = vlm.tokenizer.decode(scorer.query_ids[ends[-1] :])
    assert prompt.question in tail and tail.endswith("<|im_start|>assistant\n")
    # The shared prefix ends where the first hole image starts.
    assert scorer.split == runs[prompt.images_per_object][0]


def test_paper_prompt_text() -> None:
    prompt = layout("two")
    assert prompt.sentences == (
        "This is a cross-sectional image of a peg.",
        "This is another image of a peg from a different angle.",
        "This is a cross-sectional image of a hole.",
        "This is another image of a hole from a different angle.",
    )
    assert prompt.question == (
        "Can the peg in images 1 and 2 be perfectly inserted into the hole in images 3 and 4?\n"
        "Please answer with only yes or no."
    )
    assert "images 1, 2 and 3" in layout("three").question
    assert "peg in image 1 be" in layout("cross").question


def test_all_strategies_agree_on_full_vocabulary_probabilities(
    vlm: LocalVLM, peg: ViewPair, holes: list[ViewPair]
) -> None:
    import torch

    from bt_insert.scoring.vlm import TransformersScorer

    scorer = TransformersScorer(vlm, max_batch=2)  # three holes: two chunks
    reference = scorer.next_token_probabilities(peg, holes, "generate")
    assert reference.shape == (3, len(vlm.tokenizer))
    assert torch.allclose(reference.sum(dim=1), torch.ones(3), atol=1e-5)
    # Candidates differ, so agreement below is not between identical rows.
    assert (reference[0] - reference[1]).abs().max() > 1e-4
    for strategy in ("sequential", "batched", "prefix_cache"):
        probabilities = scorer.next_token_probabilities(peg, holes, strategy)
        assert (probabilities - reference).abs().max().item() < 1e-5, strategy


def test_answers_are_the_larger_of_yes_and_no(
    vlm: LocalVLM, peg: ViewPair, holes: list[ViewPair]
) -> None:
    from bt_insert.scoring.vlm import TransformersScorer

    scorer = TransformersScorer(vlm)
    probabilities = scorer.next_token_probabilities(peg, holes)
    for row, answer in zip(probabilities, scorer.score_holes(peg, holes), strict=True):
        p_yes, p_no = float(row[scorer.yes_id]), float(row[scorer.no_id])
        assert answer.yes == (p_yes > p_no)
        assert answer.probability == pytest.approx(max(p_yes, p_no), abs=1e-6)
    assert scorer.score_holes(peg, []) == []


def test_prefix_cache_is_computed_once_per_peg(
    vlm: LocalVLM, peg: ViewPair, holes: list[ViewPair]
) -> None:
    from bt_insert.scoring.vlm import TransformersScorer

    scorer = TransformersScorer(vlm, max_batch=8)
    suffix = len(scorer.query_ids) - scorer.split
    vlm.stats.reset()
    scorer.score_holes(peg, holes)
    assert vlm.stats.images_encoded == 2 + 2 * len(holes)
    assert vlm.stats.tokens_prefilled == scorer.split + len(holes) * suffix
    canonical = holes[0].cross
    rotations = [ViewPair(rotated(canonical, k), holes[0].angled) for k in range(4)]
    vlm.stats.reset()
    cached = scorer.next_token_probabilities(peg, rotations)
    # Rotation 0 is hole 0's query again: answered from memory. The other three encode
    # their turned crops and, once, the angled view they share; the peg is not encoded.
    assert vlm.stats.images_encoded == 3 + 1
    assert vlm.stats.tokens_prefilled == 3 * suffix
    fresh = TransformersScorer(vlm).next_token_probabilities(peg, rotations, "sequential")
    assert (cached - fresh).abs().max().item() < 1e-5
    # Another peg must not reuse the first peg's cache.
    other = pair(peg_view("hdmi"), seed=7)
    switched = scorer.next_token_probabilities(other, holes)
    expected = scorer.next_token_probabilities(other, holes, "sequential")
    assert (switched - expected).abs().max().item() < 1e-5


def test_factory_loads_the_model_through_from_pretrained(
    model_dir: Path, peg: ViewPair, holes: list[ViewPair]
) -> None:
    import torch

    from bt_insert.scoring.vlm import TransformersScorer

    config = ScoringConfig.model_validate(
        {
            "scorer": "vlm",
            "variant": "cross",
            "vlm": {"model_path": str(model_dir), "device": "cpu"},
        }
    )
    scorer = build_scorer(config)
    assert isinstance(scorer, TransformersScorer) and scorer.name == "vlm"
    assert scorer.vlm.model.dtype == torch.float32
    assert len(scorer.score_rotations(peg, holes)) == len(holes)
    direct = TransformersScorer.from_pretrained(model_dir, device="cpu", variant="cross")
    assert direct.score_holes(peg, holes) == scorer.score_holes(peg, holes)


def test_factory_loads_a_model_once_per_process(model_dir: Path) -> None:
    from bt_insert.scoring.factory import clear_model_cache
    from bt_insert.scoring.vlm import TransformersScorer

    config = ScoringConfig.model_validate(
        {"scorer": "vlm", "vlm": {"model_path": str(model_dir), "device": "cpu"}}
    )
    first, second = build_scorer(config), build_scorer(config)
    assert isinstance(first, TransformersScorer) and isinstance(second, TransformersScorer)
    assert first is not second and first.vlm is second.vlm
    half = config.model_copy(update={"vlm": config.vlm.model_copy(update={"dtype": "bfloat16"})})
    other = build_scorer(half)
    assert isinstance(other, TransformersScorer) and other.vlm is not first.vlm
    clear_model_cache()
    again = build_scorer(config)
    assert isinstance(again, TransformersScorer) and again.vlm is not first.vlm


def test_missing_model_names_the_path(tmp_path: Path) -> None:
    from bt_insert.scoring.vlm import LocalVLM, TransformersScorer

    missing = tmp_path / "no-such-model"
    with pytest.raises(InputError, match=r"no-such-model.*present locally"):
        TransformersScorer.from_pretrained(missing)
    with pytest.raises(InputError, match="present locally"):
        TransformersScorer.from_pretrained("nobody/not-in-the-cache")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="local files"):
        LocalVLM.from_pretrained(empty)


def test_yes_must_be_a_single_token(tmp_path: Path) -> None:
    from tiny_vlm import build_tiny_llava_onevision

    from bt_insert.scoring.vlm import TransformersScorer

    folder = build_tiny_llava_onevision(tmp_path / "split_yes", single_token_answers=False)
    with pytest.raises(InputError, match="'Yes' into 3 tokens"):
        TransformersScorer.from_pretrained(folder, device="cpu")


def test_three_view_variant_needs_depth(vlm: LocalVLM, holes: list[ViewPair]) -> None:
    from bt_insert.scoring.vlm import TransformersScorer

    flat_peg = pair(peg_view("usb_a", with_depth=False))
    with pytest.raises(InputError, match="depth"):
        TransformersScorer(vlm, variant="three").score_holes(flat_peg, holes)


def test_feature_baseline_ranks_identical_views_first(vlm: LocalVLM, holes: list[ViewPair]) -> None:
    from bt_insert.scoring.baselines import FeatureScorer

    scorer = FeatureScorer(vlm)
    # The peg shown with exactly the second hole's images is maximally similar to it.
    twin = holes[1]
    similarities = scorer.similarities(twin, holes)
    assert similarities[1] == pytest.approx(1.0, abs=1e-5)
    assert max(similarities[0], similarities[2]) < similarities[1]
    answers = scorer.score_holes(twin, holes)
    assert answers[1].yes and answers[1].probability == pytest.approx(1.0, abs=1e-5)


def test_name_baseline_generates_and_compares_names(
    vlm: LocalVLM, peg: ViewPair, holes: list[ViewPair]
) -> None:
    from bt_insert.scoring.baselines import NameScorer

    scorer = NameScorer(vlm, max_new_tokens=3)
    names = scorer.names(holes, "hole")
    assert len(names) == len(holes) and all(isinstance(name, str) for name in names)
    # Same images, same prompt, greedy decoding: the peg named as a hole gets the same name.
    assert scorer.names([holes[0]], "hole") == names[:1]
    assert len(scorer.score_holes(peg, holes)) == len(holes)
    rotation_answers = scorer.score_rotations(peg, holes)
    assert len(set(rotation_answers)) == 1


def test_name_words_normalise_generated_names() -> None:
    from bt_insert.scoring.baselines import name_words

    assert name_words("USB-C port.") == {"usbc"}
    assert name_words("An HDMI connector") == {"hdmi"}
    assert name_words("") == frozenset()


def test_repeated_candidates_run_once(vlm: LocalVLM, peg: ViewPair, holes: list[ViewPair]) -> None:
    import torch

    from bt_insert.scoring.vlm import TransformersScorer

    scorer = TransformersScorer(vlm)
    suffix = len(scorer.query_ids) - scorer.split
    vlm.stats.reset()
    twice = scorer.next_token_probabilities(peg, [holes[1], holes[0], holes[1]])
    assert vlm.stats.tokens_prefilled == scorer.split + 2 * suffix
    assert torch.equal(twice[0], twice[2])
    reference = scorer.next_token_probabilities(peg, [holes[1], holes[0]], "generate")
    assert (twice[:2] - reference).abs().max().item() < 1e-5


def test_prefix_attention_backend_needs_no_mask_only_when_unpadded(vlm: LocalVLM) -> None:
    import torch

    from bt_insert.scoring import prefix_attention

    assert vlm.prefix_attention
    assert vlm.model.config._attn_implementation == prefix_attention.NAME
    # Eight new queries on a cached prefix of 24: no mask, the attention aligns it.
    assert prefix_attention._mask(2, 8, 32, q_offset=24, attention_mask=torch.ones(2, 32)) is None
    padded = torch.ones(2, 32, dtype=torch.bool)
    padded[0, :3] = False
    mask = prefix_attention._mask(2, 8, 32, q_offset=24, attention_mask=padded)
    assert mask is not None and mask.shape == (2, 1, 8, 32)
    assert not mask[0, 0, :, :3].any() and mask[1, 0, -1].all()
