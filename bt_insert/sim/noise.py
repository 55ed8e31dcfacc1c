"""Sensor noise of the simulated RGB-D camera: clean by default, D435-like on request.

A :class:`NoiseProfile` turns a clean rendering into what a stereo depth camera would
deliver. The ``realistic`` profile models an Intel RealSense D435 at short range:

* depth noise whose standard deviation grows with the square of the distance
  (stereo disparity error is constant in pixels, so the depth error is ``~ z^2``):
  0.75 mm at 0.5 m;
* dropouts (depth 0) along depth discontinuities, where the two stereo views disagree;
* dropouts in slots narrower than a few pixels, where the matcher has no texture and one
  view is occluded (USB-C and the RJ45 latch slot at 0.5 m);
* a few invalid speckles anywhere;
* RGB sensor noise with a shot-noise part growing with intensity;
* lighting variation (light direction, brightness, colour tint), applied by the renderer.

Every random draw comes from the generator passed in, so a seed reproduces a frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from bt_insert.errors import InputError

NOISE_NAMES = ("none", "realistic")


@dataclass(frozen=True)
class NoiseProfile:
    """Parameters of the simulated sensor imperfections; all zero means a perfect sensor.

    Attributes:
        name: Profile name.
        depth_sigma_at_1m_mm: Standard deviation of the depth noise at 1 m; it scales
            with ``(z / 1 m)^2``.
        edge_jump_mm: Depth step between neighbouring pixels that counts as an edge.
        edge_dropout_prob: Probability that a pixel next to an edge loses its depth.
        slot_width_px: Slots of deeper surface narrower than this (pixels) lose their depth.
        slot_depth_mm: How much deeper than its surroundings a slot must be.
        slot_dropout_prob: Probability that a pixel of a narrow slot loses its depth.
        speckle_fraction: Fraction of all pixels that lose their depth at random.
        rgb_sigma: Standard deviation of the additive RGB noise (0-255 scale).
        rgb_shot: Shot-noise factor: adds ``rgb_shot * sqrt(value)`` of deviation.
        lighting_jitter: Strength of the lighting variation, 0 (none) to 1 (realistic).
    """

    name: str = "none"
    depth_sigma_at_1m_mm: float = 0.0
    edge_jump_mm: float = 3.0
    edge_dropout_prob: float = 0.0
    slot_width_px: int = 0
    slot_depth_mm: float = 2.0
    slot_dropout_prob: float = 0.0
    speckle_fraction: float = 0.0
    rgb_sigma: float = 0.0
    rgb_shot: float = 0.0
    lighting_jitter: float = 0.0

    @classmethod
    def from_name(cls, name: str) -> NoiseProfile:
        """Returns a named profile.

        Args:
            name: ``"none"`` or ``"realistic"``.

        Returns:
            The profile.

        Raises:
            InputError: If the name is unknown.
        """
        if name == "none":
            return cls()
        if name == "realistic":
            return cls(
                name="realistic",
                depth_sigma_at_1m_mm=3.0,
                edge_jump_mm=3.0,
                edge_dropout_prob=0.5,
                slot_width_px=5,
                slot_depth_mm=2.0,
                slot_dropout_prob=0.85,
                speckle_fraction=3e-4,
                rgb_sigma=2.0,
                rgb_shot=0.25,
                lighting_jitter=1.0,
            )
        raise InputError(
            f"noise profile {name!r} is unknown; choose one of {', '.join(NOISE_NAMES)}"
        )

    @property
    def is_clean(self) -> bool:
        """True when the profile changes nothing."""
        return self == NoiseProfile(name=self.name)

    def depth_sigma_mm(self, depth_mm: NDArray[np.float64]) -> NDArray[np.float64]:
        """Standard deviation of the depth noise at each depth.

        Args:
            depth_mm: Depths in mm.

        Returns:
            Standard deviations in mm, same shape.
        """
        return self.depth_sigma_at_1m_mm * (depth_mm / 1000.0) ** 2

    def corrupt_depth(
        self, depth_mm: NDArray[np.float64], rng: np.random.Generator
    ) -> NDArray[np.float64]:
        """Adds depth noise and dropouts to a clean depth image.

        Args:
            depth_mm: (H, W) clean depth in mm, 0 where nothing was hit.
            rng: Random generator.

        Returns:
            (H, W) noisy depth in mm, 0 where missing.
        """
        valid = depth_mm > 0
        out = depth_mm.copy()
        if self.depth_sigma_at_1m_mm > 0:
            out[valid] += rng.normal(size=int(valid.sum())) * self.depth_sigma_mm(depth_mm[valid])
        drop = np.zeros(depth_mm.shape, dtype=bool)
        if self.edge_dropout_prob > 0:
            drop |= _edge_pixels(depth_mm, valid, self.edge_jump_mm) & (
                rng.random(depth_mm.shape) < self.edge_dropout_prob
            )
        if self.slot_dropout_prob > 0 and self.slot_width_px > 1:
            drop |= _narrow_slot_pixels(depth_mm, valid, self.slot_width_px, self.slot_depth_mm) & (
                rng.random(depth_mm.shape) < self.slot_dropout_prob
            )
        if self.speckle_fraction > 0:
            drop |= rng.random(depth_mm.shape) < self.speckle_fraction
        out[drop | ~valid] = 0.0
        return np.maximum(out, 0.0)

    def corrupt_rgb(self, rgb: NDArray[np.uint8], rng: np.random.Generator) -> NDArray[np.uint8]:
        """Adds sensor noise to a clean colour image.

        Args:
            rgb: (H, W, 3) uint8 image.
            rng: Random generator.

        Returns:
            The noisy image, uint8.
        """
        if self.rgb_sigma <= 0 and self.rgb_shot <= 0:
            return rgb
        value = rgb.astype(np.float32)
        sigma = self.rgb_sigma + self.rgb_shot * np.sqrt(value)
        noisy = value + rng.standard_normal(size=rgb.shape, dtype=np.float32) * sigma
        return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def _edge_pixels(
    depth_mm: NDArray[np.float64], valid: NDArray[np.bool_], jump_mm: float
) -> NDArray[np.bool_]:
    """Pixels whose 3x3 neighbourhood spans a depth step larger than ``jump_mm``."""
    kernel = np.ones((3, 3), np.uint8)
    far = np.where(valid, depth_mm, 0.0).astype(np.float32)
    near = np.where(valid, depth_mm, np.inf).astype(np.float32)
    spread = cv2.dilate(far, kernel) - cv2.erode(near, kernel)
    return valid & np.isfinite(spread) & (spread > jump_mm)


def _narrow_slot_pixels(
    depth_mm: NDArray[np.float64], valid: NDArray[np.bool_], width_px: int, depth_step_mm: float
) -> NDArray[np.bool_]:
    """Pixels of deeper regions narrower than ``width_px``.

    A grey-level opening (erode, then dilate) with a ``width_px`` square removes every
    "far" region that the square does not fit in; what it removed are the narrow slots.
    """
    filled = np.where(valid, depth_mm, depth_mm[valid].max() if valid.any() else 0.0).astype(
        np.float32
    )
    kernel = np.ones((width_px, width_px), np.uint8)
    opened = cv2.morphologyEx(filled, cv2.MORPH_OPEN, kernel)
    return valid & (filled - opened > depth_step_mm)
