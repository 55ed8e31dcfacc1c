"""The paper's baselines, on the same local model as the VLM scorer.

* **Feature**: cosine similarity of image-encoder features of peg and hole views. The
  paper takes a class token; SigLIP (LLaVA-OneVision's encoder) has none, so the last
  hidden state is mean-pooled.
* **Name**: ask the model to name the peg and each hole, and compare the names.
* **No probability** is a ranking rule, :func:`bt_insert.scoring.ranking.rank_without_probability`.

Both scorers return :class:`Answer` values so that the paper's ranking applies unchanged:
Yes with probability ``s`` for a similarity ``s >= 0.5``, otherwise No with ``1 - s``,
which orders candidates by descending similarity.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import torch

from bt_insert.scoring.answer import Answer
from bt_insert.scoring.prompt import Variant, layout, object_images
from bt_insert.scoring.vlm import LocalVLM
from bt_insert.views import ViewPair

NAME_QUESTION = (
    "What is the name of this {obj}, for example HDMI or USB-C? Answer with the name only."
)
GENERIC_WORDS = frozenset(
    {"a", "an", "the", "connector", "port", "plug", "socket", "jack", "hole", "peg", "cable"}
)


def similarity_answer(similarity: float) -> Answer:
    """Turns a similarity in [0, 1] into an answer that ranks by the similarity.

    Args:
        similarity: 1 means identical.

    Returns:
        Yes with ``similarity`` when it is at least 0.5, otherwise No with ``1 - similarity``.
    """
    s = min(1.0, max(0.0, similarity))
    return Answer(yes=True, probability=s) if s >= 0.5 else Answer(yes=False, probability=1.0 - s)


def name_words(name: str) -> frozenset[str]:
    """Normalised content words of a model-given name (``"USB-C port."`` -> ``{"usbc"}``).

    Args:
        name: Generated text.

    Returns:
        Lower-case words without punctuation and without generic words.
    """
    words = re.findall(r"[a-z0-9]+", re.sub(r"[-_]", "", name.lower()))
    return frozenset(word for word in words if word not in GENERIC_WORDS)


class FeatureScorer:
    """Cosine similarity of mean-pooled vision-tower features, view by view.

    Args:
        vlm: The loaded model.
        variant: Which views are compared (the same kinds as the prompt variants).
    """

    name = "feature"

    def __init__(self, vlm: LocalVLM, *, variant: Variant = "two") -> None:
        self.vlm = vlm
        self.layout = layout(variant)

    def similarities(self, peg: ViewPair, candidates: Sequence[ViewPair]) -> list[float]:
        """Mean over views of the cosine similarity mapped to [0, 1].

        Args:
            peg: Views of the peg.
            candidates: Views of the holes.

        Returns:
            One similarity per candidate.
        """
        if not candidates:
            return []
        per_object = self.layout.images_per_object
        images = object_images(peg, self.layout)
        for candidate in candidates:
            images.extend(object_images(candidate, self.layout))
        with torch.inference_mode():
            features = self.vlm.vision_embeddings(images)
        peg_features = features[:per_object]
        result = []
        for index in range(len(candidates)):
            hole_features = features[(index + 1) * per_object : (index + 2) * per_object]
            cosine = torch.nn.functional.cosine_similarity(peg_features, hole_features, dim=-1)
            result.append(float((cosine.mean() + 1.0) / 2.0))
        return result

    def score_holes(self, peg: ViewPair, holes: Sequence[ViewPair]) -> list[Answer]:
        """Similarity answers per hole.

        Args:
            peg: Views of the peg.
            holes: Views of the holes.

        Returns:
            One answer per hole.
        """
        return [similarity_answer(s) for s in self.similarities(peg, holes)]

    def score_rotations(self, peg: ViewPair, rotations: Sequence[ViewPair]) -> list[Answer]:
        """Similarity answers per rotated canonical hole crop.

        Args:
            peg: Views of the peg.
            rotations: Rotated canonical hole crops with the hole's angled view.

        Returns:
            One answer per rotation.
        """
        return self.score_holes(peg, rotations)


class NameScorer:
    """Names the peg and each hole with a short greedy generation and compares the names.

    The images are fixed to the paper's two views per object. The similarity is the
    overlap (Jaccard index) of the normalised name words, so "USB-C port" matches "USB-C".

    Args:
        vlm: The loaded model.
        max_new_tokens: Longest name generated.
    """

    name = "name"

    def __init__(self, vlm: LocalVLM, *, max_new_tokens: int = 8) -> None:
        self.vlm = vlm
        self.layout = layout("two")
        self.max_new_tokens = max_new_tokens

    def _prompt_ids(self, obj: str) -> list[int]:
        token = self.vlm.image_token
        lines = [
            f"{token} This is a cross-sectional image of a {obj}.",
            f"{token} This is another image of a {obj} from a different angle.",
            NAME_QUESTION.format(obj=obj),
        ]
        return self.vlm.prompt_ids("\n".join(lines))

    @torch.inference_mode()
    def names(self, objects: Sequence[ViewPair], obj: str) -> list[str]:
        """Asks the model to name each object, in one batched greedy generation.

        Args:
            objects: Views of pegs or holes.
            obj: ``"peg"`` or ``"hole"``, used in the question.

        Returns:
            The generated names, stripped.
        """
        if not objects:
            return []
        ids = self._prompt_ids(obj)
        images = [image for pair in objects for image in object_images(pair, self.layout)]
        pixels, sizes = self.vlm.pixel_values(images)
        device = self.vlm.device
        input_ids = torch.tensor([ids] * len(objects), device=device)
        output = self.vlm.model.generate(
            input_ids=input_ids,
            attention_mask=torch.ones_like(input_ids),
            pixel_values=pixels,
            image_sizes=sizes,
            batch_num_images=torch.tensor([2] * len(objects), device=device),
            max_new_tokens=self.max_new_tokens,
            do_sample=False,
        )
        self.vlm.stats.images_encoded += len(images)
        new_tokens = output[:, input_ids.shape[1] :]
        return [
            text.strip()
            for text in self.vlm.tokenizer.batch_decode(new_tokens, skip_special_tokens=True)
        ]

    def score_holes(self, peg: ViewPair, holes: Sequence[ViewPair]) -> list[Answer]:
        """Compares the peg's name with each hole's.

        Args:
            peg: Views of the peg.
            holes: Views of the holes.

        Returns:
            One answer per hole.
        """
        peg_words = name_words(self.names([peg], "peg")[0])
        answers = []
        for hole_name in self.names(holes, "hole"):
            hole_words = name_words(hole_name)
            union = peg_words | hole_words
            overlap = len(peg_words & hole_words) / len(union) if union else 0.0
            answers.append(similarity_answer(overlap))
        return answers

    def score_rotations(self, peg: ViewPair, rotations: Sequence[ViewPair]) -> list[Answer]:
        """Names cannot tell rotations apart; every rotation gets the same answer.

        Args:
            peg: Views of the peg.
            rotations: Rotated canonical hole crops with the hole's angled view.

        Returns:
            One answer per rotation (equal, so the ranking keeps their order).
        """
        if not rotations:
            return []
        answer = self.score_holes(peg, rotations[:1])[0]
        return [answer] * len(rotations)
