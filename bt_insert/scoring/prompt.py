"""The paper's matching prompt and the ablation variants, with images in order.

A prompt is a sequence of image slots and text; :func:`render_body` writes it with the
model's image placeholder at each slot, so the model's own chat template can wrap it
(stock templates move every image before the text, which loses the interleaving).
The peg's images always come first: they are the prefix shared by every candidate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from bt_insert.errors import InputError
from bt_insert.views import View, ViewPair

Variant = Literal["two", "cross", "angled", "three"]
ImageKind = Literal["cross", "angled", "depth"]
VARIANTS: dict[str, tuple[ImageKind, ...]] = {
    "two": ("cross", "angled"),
    "cross": ("cross",),
    "angled": ("angled",),
    "three": ("cross", "angled", "depth"),
}
"""Images per object for each variant: the paper's two views and its ablations."""

QUESTION = (
    "Can the {peg_ref} be perfectly inserted into the {hole_ref}?\n"
    "Please answer with only yes or no."
)


def _sentence(kind: ImageKind, position: int, obj: str) -> str:
    if kind == "cross":
        return f"This is a cross-sectional image of a {obj}."
    if kind == "angled":
        if position == 0:
            return f"This is an image of a {obj} from an angle."
        return f"This is another image of a {obj} from a different angle."
    return f"This is a depth image of a {obj}, brighter is nearer."


def _reference(obj: str, numbers: list[int]) -> str:
    if len(numbers) == 1:
        return f"{obj} in image {numbers[0]}"
    listed = ", ".join(str(n) for n in numbers[:-1])
    return f"{obj} in images {listed} and {numbers[-1]}"


@dataclass(frozen=True)
class PromptLayout:
    """Text around the image slots of one query.

    Attributes:
        variant: Which views of each object are shown.
        kinds: Image kinds per object, in order.
        sentences: One sentence per image slot (peg images, then hole images).
        question: The closing question.
    """

    variant: Variant
    kinds: tuple[ImageKind, ...]
    sentences: tuple[str, ...]
    question: str

    @property
    def images_per_object(self) -> int:
        """Number of images of the peg (and of each hole) in a query."""
        return len(self.kinds)


def layout(variant: Variant) -> PromptLayout:
    """Builds the paper's prompt for a variant.

    ``"two"`` reproduces the paper exactly: peg cross-section, peg angled, hole
    cross-section, hole angled, then "Can the peg in images 1 and 2 be perfectly inserted
    into the hole in images 3 and 4? Please answer with only yes or no."

    Args:
        variant: ``"two"``, ``"cross"``, ``"angled"`` or ``"three"``.

    Returns:
        The layout.

    Raises:
        InputError: For an unknown variant.
    """
    if variant not in VARIANTS:
        raise InputError(
            f"scoring.variant: unknown prompt variant {variant!r}, expected one of {list(VARIANTS)}"
        )
    kinds = VARIANTS[variant]
    n = len(kinds)
    sentences = tuple(_sentence(k, i, "peg") for i, k in enumerate(kinds)) + tuple(
        _sentence(k, i, "hole") for i, k in enumerate(kinds)
    )
    question = QUESTION.format(
        peg_ref=_reference("peg", list(range(1, n + 1))),
        hole_ref=_reference("hole", list(range(n + 1, 2 * n + 1))),
    )
    return PromptLayout(variant=variant, kinds=kinds, sentences=sentences, question=question)


def render_body(prompt: PromptLayout, image_placeholder: str) -> str:
    """Writes the user message with a placeholder at every image slot, in order.

    Args:
        prompt: The layout.
        image_placeholder: The model's image token as text (``"<image>"`` for LLaVA).

    Returns:
        ``"<image> This is a cross-sectional image of a peg.\\n<image> ...\\nCan the ..."``.
    """
    lines = [f"{image_placeholder} {sentence}" for sentence in prompt.sentences]
    return "\n".join([*lines, prompt.question])


def depth_image(view: View) -> NDArray[np.uint8]:
    """Renders a view's depth as a grey RGB image, nearer brighter, missing black.

    Args:
        view: A view with ``depth_mm``.

    Returns:
        (H, W, 3) uint8 image.

    Raises:
        InputError: If the view has no depth.
    """
    if view.depth_mm is None:
        raise InputError(
            "prompt variant 'three' needs depth on the cross views (depth_mm is missing)"
        )
    depth = view.depth_mm.astype(np.float32)
    valid = depth > 0
    grey = np.zeros(depth.shape, np.uint8)
    if valid.any():
        near, far = np.percentile(depth[valid], [1.0, 99.0])
        span = max(float(far - near), 1e-3)
        grey[valid] = np.clip(255.0 * (far - depth[valid]) / span * 0.8 + 51.0, 0, 255).astype(
            np.uint8
        )
    return np.asarray(cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB), np.uint8)


def object_images(pair: ViewPair, prompt: PromptLayout) -> list[NDArray[np.uint8]]:
    """The images of one object (peg or hole) that fill its slots, in order.

    Args:
        pair: The object's views.
        prompt: The layout.

    Returns:
        RGB images.

    Raises:
        InputError: If the variant needs depth the cross view does not have.
    """
    images = []
    for kind in prompt.kinds:
        if kind == "cross":
            images.append(pair.cross.image)
        elif kind == "angled":
            images.append(pair.angled.image)
        else:
            images.append(depth_image(pair.cross))
    return images
