"""Views of a peg or a hole as the scorers consume them.

Perception produces hole views from the wrist camera; peg views come from a peg camera
or from image files. Scorers only see these types, so they never depend on perception.

Handedness: every view is shown as seen from above the workpiece. A peg camera looks up
at the tip, so :func:`bt_insert.perception.view_capture.peg_views_from_camera` flips its
images left-right; a peg view and its mating hole's view are then congruent up to a
rotation. Peg image files shot from below need ``scoring.geometric.peg_mirror:
horizontal``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from bt_insert.cell import CameraIntrinsics
from bt_insert.errors import InputError

ViewKind = Literal["cross", "angled"]


@dataclass(frozen=True)
class View:
    """One image of a peg tip or a hole opening.

    Attributes:
        image: (H, W, 3) uint8 RGB crop, the object centred.
        kind: ``"cross"`` for the top-down cross-sectional view, ``"angled"`` for the
            oblique one.
        mm_per_px: Scale at the opening (or peg tip) plane for cross views; None when unknown
            (files without a scale, angled views).
        depth_mm: Optional (H, W) float depth crop aligned with ``image``, 0 = missing.
        mask: Optional (H, W) bool mask of the opening (hole) or tip face (peg).
        intrinsics: Optional pinhole intrinsics of the crop itself (principal point shifted
            by the crop offset), so pixels of the view can be back-projected.
        T_world_camera: Optional pose of the camera that took the view, at capture.
    """

    image: NDArray[np.uint8]
    kind: ViewKind
    mm_per_px: float | None = None
    depth_mm: NDArray[np.float32] | None = None
    mask: NDArray[np.bool_] | None = None
    intrinsics: CameraIntrinsics | None = None
    T_world_camera: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.image.ndim != 3 or self.image.shape[2] != 3 or self.image.dtype != np.uint8:
            raise InputError(
                f"View: image must be (H, W, 3) uint8, got {self.image.shape} {self.image.dtype}"
            )
        for name, extra in (("depth_mm", self.depth_mm), ("mask", self.mask)):
            if extra is not None and extra.shape != self.image.shape[:2]:
                raise InputError(
                    f"View: {name} shape {extra.shape} differs from image {self.image.shape[:2]}"
                )
        if self.mm_per_px is not None and not self.mm_per_px > 0:
            raise InputError(f"View: mm_per_px must be positive, got {self.mm_per_px}")


@dataclass(frozen=True)
class ViewPair:
    """The method's two views of one object: cross-sectional and angled.

    Attributes:
        cross: Top-down cross-sectional view.
        angled: Oblique view (30 degrees by default).
    """

    cross: View
    angled: View
