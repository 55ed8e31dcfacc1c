"""Every tunable of bt_insert as pydantic models, with the paper's values as defaults.

A configuration is one YAML mapping whose top-level keys are the sections below. Unknown
keys are errors. Loading goes through :func:`load_config`, which reports the offending key
path and the reason, e.g. ``cell.yaml: insertion.spiral.max_radius_mm: Input should be
greater than 0``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from bt_insert.errors import ConfigError, InputError
from bt_insert.ft_model import Payload, SensorModel
from bt_insert.geometry import check_transform
from bt_insert.inputs import MAX_CONFIG_BYTES, load_yaml

Coordinate = Annotated[float, Field(ge=-10_000.0, le=10_000.0)]
"""A world coordinate in mm: the reach of any arm is well inside 10 m."""
GraspOffset = Annotated[float, Field(ge=-50.0, le=50.0)]
GraspTilt = Annotated[float, Field(ge=-45.0, le=45.0)]
FreeSetCoordinate = Annotated[float, Field(ge=-10.0, le=10.0)]
"""A vertex coordinate of a plug's free set in its mate, mm: plays are tenths of a mm."""
MAX_N_ID = 32
"""Most holes an episode tries (the tree holds N_ID x N_SE2 attempt subtrees)."""
YAW_CANDIDATE_COUNTS = {"rect4": 4, "fine": 12}
"""Yaw hypotheses each ``scoring.yaw_candidates`` setting ranks."""
MAX_N_SE2 = max(YAW_CANDIDATE_COUNTS.values())
MIN_CYCLE_TIME_S = 0.0005
"""Shortest control cycle: faster than any industrial controller's real-time interface."""
MAX_CYCLE_TIME_S = 0.1


class Section(BaseModel):
    """Base of every configuration section: unknown keys are rejected."""

    # NaN and infinity are never a valid setting: NaN compares false against every limit.
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class DetectionConfig(Section):
    """Hole detection on the overview image."""

    segmenter: Literal["classical", "fastsam", "sam"] = "classical"
    weights: Path | None = Field(None, description="FastSAM .pt file or SAM model directory")
    z_threshold_mm: float = Field(
        50.0, ge=-1000, le=1000, description="Masks whose mean height is below are dropped"
    )
    overview_height_mm: float = Field(
        500.0, gt=0, le=2000, description="Camera height above the table"
    )
    overview_xy_mm: tuple[Coordinate, Coordinate] = Field(
        (400.0, 0.0), description="World xy above which the overview is taken (rough hole area)"
    )
    min_hole_area_mm2: float = Field(3.0, gt=0, le=1e5)
    max_hole_area_mm2: float = Field(1500.0, gt=0, le=1e5)
    plane_distance_mm: float = Field(1.0, gt=0, le=50, description="RANSAC inlier distance")
    below_plane_mm: float = Field(
        3.0,
        gt=0,
        le=100,
        description="Depth below the plate that marks a hole (4 sigma of noise at 0.5 m)",
    )
    ring_width_mm: float = Field(
        3.0, gt=0, le=100, description="Ring around a hole for the plate plane"
    )

    @model_validator(mode="after")
    def _areas_ordered(self) -> DetectionConfig:
        if self.min_hole_area_mm2 >= self.max_hole_area_mm2:
            raise ValueError("min_hole_area_mm2 must be smaller than max_hole_area_mm2")
        return self


class PegViewsConfig(Section):
    """Where the peg's two views come from."""

    source: Literal["camera", "files"] = "camera"
    cross_section: Path | None = None
    angled: Path | None = None

    @model_validator(mode="after")
    def _files_given(self) -> PegViewsConfig:
        if self.source == "files" and (self.cross_section is None or self.angled is None):
            raise ValueError("source 'files' needs both cross_section and angled image paths")
        return self

    def image_paths(self) -> tuple[Path, Path]:
        """The cross-sectional and angled peg images of ``source: files``.

        Returns:
            ``(cross_section, angled)``.

        Raises:
            ConfigError: If either path is unset (possible only when the model was changed
                after validation); the message names the key path.
        """
        if self.cross_section is None or self.angled is None:
            missing = "cross_section" if self.cross_section is None else "angled"
            raise ConfigError(f"views.peg.{missing}: no image path given for source 'files'")
        return self.cross_section, self.angled


class ViewsConfig(Section):
    """Per-candidate views: top-down cross-section and an angled view."""

    angled_view_deg: float = Field(30.0, ge=0, lt=90)
    angled_azimuth_deg: float = Field(
        -90.0,
        ge=-360,
        le=360,
        description="World yaw of the direction from the hole to the angled camera",
    )
    view_distance_mm: float = Field(
        300.0,
        gt=0,
        le=2000,
        description="Camera distance for hole close-ups (a D435 sees nothing closer than 280 mm)",
    )
    crop_size_px: int = Field(256, ge=16, le=2048)
    crop_margin_mm: float = Field(6.0, ge=0, le=100, description="Margin around the hole in a crop")
    peg: PegViewsConfig = PegViewsConfig()


class VLMConfig(Section):
    """Local transformers vision-language model."""

    model_path: str = Field(
        "llava-hf/llava-onevision-qwen2-7b-ov-hf",
        description="Local directory or a repo id already in the local Hugging Face cache",
    )
    device: str = "auto"
    dtype: Literal["auto", "float32", "bfloat16", "float16"] = "auto"
    max_batch: int = Field(8, ge=1, le=1024)


class RemoteConfig(Section):
    """OpenAI-compatible chat-completions server (vLLM, SGLang)."""

    url: str = "http://127.0.0.1:8000/v1"
    model: str = "llava-hf/llava-onevision-qwen2-7b-ov-hf"
    api_key_env: str = Field(
        "BT_INSERT_API_KEY",
        pattern=r"^[A-Za-z_][A-Za-z0-9_]*$",
        description="Environment variable holding the API key (the key is never in a file)",
    )
    allow_insecure_http: bool = Field(
        False,
        description="Allow plain http to a host other than loopback (key and images unencrypted)",
    )
    timeout_s: float = Field(60.0, gt=0, le=3600)
    retries: int = Field(2, ge=0, le=20)
    verify_tls: bool = True
    top_logprobs: int = Field(20, ge=2, le=100)


class GeometricConfig(Section):
    """The weight-free default scorer: peg cross-section fitted into the hole opening."""

    grid_mm: float = Field(
        0.2, ge=0.01, le=5, description="Cell size both cross views are resampled to"
    )
    yes_threshold: float = Field(
        0.75, gt=0, lt=1, description="Fit score where Yes and No are even"
    )
    temperature: float = Field(0.05, gt=0, le=10, description="Width of the fit-score logistic")
    peg_mirror: Literal["horizontal", "vertical", "none"] = Field(
        "none", description="Mirror left in peg views (camera views are un-mirrored already)"
    )
    max_rotation_error_deg: float = Field(
        45.0, ge=0, le=90, description="Misalignment searched per yaw rotation"
    )
    collision_tolerance_mm: float = Field(
        0.3, ge=0, le=10, description="Peg overlap this thin is not a collision"
    )


SCORERS = ("default", "vlm", "remote", "surrogate")
"""Scorers the command line offers (the paper's baselines are ``eval matching`` variants)."""
InnerScorerName = Literal["default", "vlm", "remote", "feature", "name"]


class SurrogateConfig(Section):
    """The surrogate scorer: another scorer's answers with a VLM's errors at set rates.

    The defaults are a model derived from the paper's tables (docs/evaluation.md, "The
    surrogate scorer"), not a measurement.
    """

    inner: InnerScorerName = Field("default", description="Scorer whose answers are taken as right")
    identification_accuracy: float = Field(
        37.0 / 41.0, ge=0, le=1, description="Hole queries that keep the inner best first"
    )
    yaw_flip_rate: float = Field(
        10.0 / 41.0, ge=0, le=1, description="Keyed rotation queries that put the flip first"
    )
    seed: int = Field(0, ge=0, le=2**32 - 1, description="Mixed with each query's image bytes")


class ScoringConfig(Section):
    """Peg-hole matching and yaw ranking."""

    scorer: Literal["default", "vlm", "remote", "feature", "name", "surrogate"] = Field(
        "default",
        description="default = geometric (no weights); feature and name are paper baselines; "
        "surrogate = scoring.surrogate.inner with injected errors",
    )
    variant: Literal["two", "cross", "angled", "three"] = "two"
    yaw_candidates: Literal["rect4", "fine"] = Field(
        "fine",
        description="fine = twelve rotations 30 degrees apart, each refined by the scorer's "
        "residual angle (measured closer on the built-in scenes); rect4 = the paper's four "
        "rotations of the minimum-area rectangle",
    )
    geometric: GeometricConfig = GeometricConfig()
    surrogate: SurrogateConfig = SurrogateConfig()
    vlm: VLMConfig = VLMConfig()
    remote: RemoteConfig = RemoteConfig()


class SpiralConfig(Section):
    """Archimedean spiral search."""

    max_radius_mm: float = Field(
        6.0,
        gt=0,
        le=50,
        description=(
            "Largest offset searched: it must cover the hole-centre error perception leaves"
            " (the error budget's p95 localisation error; 5.8 mm on the realistic preset)"
        ),
    )
    turns: float = Field(
        21.0,
        gt=0,
        le=200,
        description=(
            "Turns out to max_radius_mm. The pitch (max_radius_mm / turns, 0.29 mm) must stay"
            " below twice the capture range of the tightest plug at contact_force_n: an"
            " HDMI or USB-C plug has 0.05 mm of play, and 1 N on a 45 degree lead-in pushes"
            " the wrist (5 N/mm) only 0.1 mm further"
        ),
    )
    tangential_speed_mm_s: float = Field(4.0, gt=0, le=100)
    pause_drop_mm: float = Field(
        0.2,
        gt=0,
        le=20,
        description="Drop below the contact height that pauses the spiral (peg falling in)",
    )
    stuck_timeout_s: float = Field(
        1.0,
        gt=0,
        le=60,
        description=(
            "Paused this long without sinking further: the spiral moves on when the peg is"
            " free laterally, and fails when the lateral force shows it caught"
        ),
    )
    catch_force_n: float = Field(
        1.0,
        gt=0,
        le=100,
        description=(
            "Lateral force while moving that shows a wall holding the peg (sliding on the"
            " plate takes only its friction, about 0.3 N at 1 N): the spiral pauses so the"
            " peg can sink, and arms this again once the force has fallen below it"
        ),
    )
    jam_force_n: float = Field(
        3.0,
        gt=0,
        le=100,
        description=(
            "Lateral force that shows the peg caught in an opening: a stuck spiral fails"
            " instead of moving on, a moving one fails instead of dragging it"
        ),
    )

    sizing: Literal["belief", "fixed"] = Field(
        "belief",
        description=(
            "belief: each spiral reaches coverage_sigmas of the hole belief's major sigma"
            " (between min_radius_mm and max_radius_mm) at the pitch max_radius_mm / turns;"
            " fixed: every spiral is max_radius_mm and turns (the paper's 5 mm and 10 turns"
            " is this with those values)"
        ),
    )
    coverage_sigmas: float = Field(
        2.45,
        gt=0,
        le=10,
        description="Belief sigmas a spiral covers (2.45: 95 % of a 2-D Gaussian)",
    )
    min_radius_mm: float = Field(
        1.0,
        gt=0,
        le=50,
        description="Smallest spiral, even for a belief sharper than the capture",
    )

    @property
    def pitch_mm(self) -> float:
        """Radial gain per turn: ``max_radius_mm / turns``."""
        return self.max_radius_mm / self.turns

    @model_validator(mode="after")
    def _catch_below_jam(self) -> SpiralConfig:
        if self.catch_force_n >= self.jam_force_n:
            raise ValueError(
                f"catch_force_n ({self.catch_force_n}) must be below jam_force_n "
                f"({self.jam_force_n}): a caught peg is given its pause before the spiral fails"
            )
        return self


class BeliefConfig(Section):
    """The belief of each hole's position, updated from what the attempts felt.

    See :mod:`bt_insert.belief`. The prior is perception's estimate with
    ``prior_sigma_mm``; each failed attempt's search, entries and pauses update it, and the
    next attempt at the hole aims at its mean.
    """

    enabled: bool = Field(
        True, description="Re-localise from attempts; False: every attempt aims at the prior"
    )
    prior_sigma_mm: float = Field(
        2.4,
        gt=0,
        le=50,
        description=(
            "1-sigma error per axis of perception's hole position (hand-eye calibration,"
            " depth, the arm's accuracy): the realistic preset's p95 localisation error"
            " of 5.8 mm is 2.45 sigma; measure it for your cell (eval e2e's error budget)"
        ),
    )
    resolution_mm: float = Field(
        0.2, gt=0, le=5, description="Grid cell of the belief: finer than the capture"
    )
    capture_mm: float = Field(
        0.5,
        gt=0,
        le=20,
        description=(
            "How far off an opening still takes the peg: clearance plus lead-in chamfer"
            " (0.05 mm and 0.3-0.5 mm for consumer connectors)"
        ),
    )
    detection_probability: float = Field(
        0.7,
        ge=0,
        le=1,
        description=(
            "Chance that a search passing over the hole enters it: the chance that the"
            " yaw tried is right (0.8 for the best hypothesis on the built-in scenes)"
            " times that of entering when right (0.9: a peg can stall on a lead-in)"
        ),
    )
    entry_confidence: float = Field(
        0.9,
        ge=0,
        le=1,
        description="Chance that an opening the peg entered is the hole aimed at",
    )
    pause_weight: float = Field(
        0.3,
        ge=0,
        le=1,
        description=(
            "Share of the likelihood a spiral pause (lead-in, wall) gives to an opening"
            " edge of this hole, not another feature"
        ),
    )


class SeatConfig(Section):
    """The force-limited push that seats a peg after it dropped in."""

    force_n: float = Field(
        12.0,
        gt=0,
        le=1000,
        description=(
            "Largest pressing force of the push; at most 80 % of safety.max_force_n, so the"
            " force guard never trips while seating. A plug needing more ends not inserted."
        ),
    )
    force_rate_n_s: float = Field(
        25.0, gt=0, le=1000, description="Ramp of the pressing force, from the first contact on"
    )
    damping_n_s_per_mm: float = Field(
        2.0,
        gt=0,
        le=100,
        description=(
            "Admittance damping of the push: stiffer than the contact hold, so the force"
            " settles on a rigid floor without overshoot"
        ),
    )
    max_speed_mm_s: float = Field(3.0, gt=0, le=100, description="Fastest descent of the push")
    force_tolerance_n: float = Field(
        0.5, gt=0, le=50, description="Within this of force_n the push counts as at full force"
    )
    depth_mm: float | None = Field(
        None,
        gt=0,
        le=200,
        description=(
            "Depth below the contact height at which the held plug is seated (its insertion"
            " depth, a datasheet figure). None: the cell's figure for its peg (the simulated"
            " cell knows its plug); a real cell needs it set"
        ),
    )
    depth_tolerance_mm: float = Field(
        0.5,
        gt=0,
        le=20,
        description=(
            "Seated when within this of depth_mm; deeper than depth_mm by more is an opening"
            " that is not the plug's mate (its shell would have met the receptacle)"
        ),
    )
    settle_s: float = Field(
        0.2,
        gt=0,
        le=10,
        description="Not sinking under the full force for this long ends the push",
    )
    timeout_s: float = Field(10.0, gt=0, le=600, description="The push fails after this long")
    axial_stiffness_n_per_mm: float = Field(
        40.0,
        gt=0,
        le=1e5,
        description=(
            "Stiffness from the tool flange to the peg tip along the tool axis (gripper"
            " fingers, grasp, sensor): a depth read under another force than the"
            " reference's is corrected by the force difference over it. Measure it: the"
            " tool's travel between two pressing forces on the plate"
        ),
    )
    reseat_attempts: int = Field(
        1,
        ge=0,
        le=10,
        description=(
            "Re-seats after a push that stops short of the insertion depth in an opening (on"
            " a tongue or pin, wedged by a tilt, held by the friction of a lateral preload):"
            " each lifts the plug, re-centres the setpoint on it, wiggles and pushes again,"
            " before the attempt fails and the tree moves on to the next yaw. 0 disables."
            " One: in the simulator's trials of every plug in its mate the first re-seat"
            " freed most of the plugs stopped short and a second none of the others, and a"
            " re-seat that fails again costs about 1.8 s of cell time"
        ),
    )
    reseat_lift_mm: float = Field(
        0.5,
        gt=0,
        le=5,
        description=(
            "Rise above where the push's force has relaxed: enough to take the plug off a"
            " tongue or pin face it pressed on, less than insertion.insertion_depth_mm, so"
            " the plug stays inside the opening's walls (past its 0.35 mm lead-in)"
        ),
    )
    reseat_pull_force_n: float = Field(
        2.0,
        gt=0,
        le=100,
        description=(
            "The lift stops where it pulls this hard: more than the wall friction a lateral"
            " preload of insertion.spiral.jam_force_n leaves (0.4 x 3 N), far less than a"
            " receptacle's detents hold a plug with (5-44 N): a plug held is not pulled out"
        ),
    )
    reseat_stiffness_n_per_mm: float = Field(
        5.0,
        gt=0,
        le=10_000,
        description=(
            "Lateral stiffness of the wrist (stiffness controller, sensor and gripper in"
            " series): the lateral force over it is how far the setpoint stands off the"
            " plug the walls hold, the step the re-seat re-centres by. 5 N/mm, the wrist the"
            " spiral's pitch is sized for (insertion.spiral.turns); measure yours by pushing"
            " the held plug sideways against a stop"
        ),
    )
    reseat_wiggle_mm: float = Field(
        0.1,
        ge=0,
        le=2,
        description=(
            "Amplitude along each axis of the figure eight the re-seat's push draws around"
            " the re-centred point: half the 0.1-0.3 mm play of a consumer connector in its"
            " mate, so the plug is swept across its clearance (a tilted one out of its"
            " wedge) and presses the walls with at most the wrist's stiffness times it"
            " beyond; 0 pushes without a wiggle"
        ),
    )
    reseat_wiggle_speed_mm_s: float = Field(
        2.0,
        gt=0,
        le=100,
        description=(
            "Top speed along the figure eight, that of the fit probe's legs"
            " (insertion.wiggle.speed_mm_s): at reseat_wiggle_mm it draws one in 0.7 s, once"
            " or twice while the push's force ramps to force_n (0.45 s at force_rate_n_s)"
            " and settles, slow enough for the arm's jerk limit to keep its amplitude"
        ),
    )

    @model_validator(mode="after")
    def _pull_below_push(self) -> SeatConfig:
        if self.reseat_pull_force_n > self.force_n:
            raise ValueError(
                f"reseat_pull_force_n ({self.reseat_pull_force_n} N) must not exceed force_n "
                f"({self.force_n} N): the re-seat's lift only relieves the push"
            )
        return self


class WiggleConfig(Section):
    """The lateral probe that checks a seated peg is held by the walls of its hole."""

    travel_mm: float = Field(
        1.5,
        gt=0,
        le=20,
        description=(
            "Longest travel of a leg, from the middle to the first wall and from where the"
            " plug touched it to the opposite wall: a leg that meets no wall within it shows"
            " a peg that is not in a fitting hole. More than the widest free set of a mate"
            " (1.04 mm for the printed triangle) plus the wrist's deflection at force_n"
            " (0.4 mm at 5 N/mm)"
        ),
    )
    force_n: float = Field(
        2.0,
        gt=0,
        le=100,
        description=(
            "Lateral force against the motion that counts as a wall: above friction, and"
            " above what climbs a 45 degree lead-in under press_force_n"
            " (press (1 + mu) / (1 - mu), 1.2 N at mu 0.4), which a vertical wall resists"
        ),
    )
    onset_fraction: float = Field(
        0.5,
        gt=0,
        lt=1,
        description=(
            "Share of force_n from which a leg's force-displacement ramp is measured, to"
            " take the wrist's compliance out of the play"
        ),
    )
    directions: int = Field(
        4,
        ge=2,
        le=8,
        description=(
            "Probe axes, spread evenly over a half turn from the tool's x axis: 2 probes x"
            " and y, 4 the diagonals too (a round plug in a square opening travels 1.41"
            " times its play along them, in its round mate its play); each axis costs about"
            " 1.4 s"
        ),
    )
    free_set_mm: tuple[tuple[FreeSetCoordinate, FreeSetCoordinate], ...] | None = Field(
        None,
        description=(
            "Free set of the held plug in its mate: the positions of its centre where it"
            " fits, polygon vertices [x, y] in the plug's frame, mm (a rectangle of the play"
            " along each side for a rectangular plug; only the shape counts, not where it"
            " lies; its convex hull is taken); the verdict allows along each probe axis its"
            " extent along it plus play_tolerance_mm. None: a disc of expected_play_mm, else"
            " the cell's free set (the simulated cell computes it from its plug and mates)"
        ),
    )
    expected_play_mm: float | None = Field(
        None,
        gt=0,
        le=20,
        description=(
            "Lateral play of the held plug in its mate, compliance taken out, the same in"
            " every direction (a round free set; give free_set_mm for any other); None:"
            " the cell's free set, else a disc of 0.3 mm (the upper clearance of consumer"
            " connectors)"
        ),
    )
    play_tolerance_mm: float = Field(
        0.1,
        ge=0,
        le=5,
        description=(
            "Measured play allowed along a probe axis beyond the extent of the mate's free"
            " set along it; more is a larger opening than the mate, or one of another shape."
            " It covers the probe's scatter: in eval fit (1,200 trials) no plug in its mate"
            " read more than the extent; a real arm adds its repeatability at each wall"
            " (0.02 mm for a MELFA RV-4FRL) and the sensor's noise over the force ramp"
        ),
    )
    speed_mm_s: float = Field(2.0, gt=0, le=100)
    press_force_n: float = Field(
        0.5,
        gt=0,
        le=100,
        description="Pressing force held while wiggling (light: friction stays low)",
    )
    damping_n_s_per_mm: float = Field(
        2.0,
        gt=0,
        le=100,
        description="Admittance damping of the press: it relaxes from the seating push smoothly",
    )
    max_speed_mm_s: float = Field(2.0, gt=0, le=100, description="Fastest axial speed of the press")
    settle_s: float = Field(
        1.0,
        gt=0,
        le=60,
        description=(
            "Longest wait for the press to relax to press_force_n, and the wrist's lateral"
            " deflection left by the seat push to go slack, before the probe"
        ),
    )

    @field_validator("free_set_mm")
    @classmethod
    def _free_set_is_a_polygon(
        cls, value: tuple[tuple[float, float], ...] | None
    ) -> tuple[tuple[float, float], ...] | None:
        if value is None:
            return value
        if len(value) < 3:
            raise ValueError(f"a polygon needs at least 3 vertices, got {len(value)}")
        xy = np.asarray(value, dtype=float)
        twice_area = np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
        if abs(twice_area) < 1e-8:
            raise ValueError("the vertices enclose no area")
        return value


class TouchConfig(Section):
    """Touching the plate beside a hole to measure its height before the attempts there.

    Perception's plate height carries the depth camera's and the hand-eye calibration's
    errors (several mm); every depth the executive judges (entered, seated) is measured
    from the plate, so the peg first touches the plate beside the hole. The touch starts
    ``insertion.plate_clearance_mm`` above perception's height and looks as far below it;
    a touch farther off than that is not the plate.
    """

    enabled: bool = Field(True, description="Touch the plate beside each hole tried")
    reuse_within_mm: float = Field(
        80.0,
        ge=0,
        le=1000,
        description=(
            "A hole this close to one whose plate was touched takes its plate height from"
            " that touch and perception's plate slope, skipping its own touch (its attempts"
            " judge depths from the rim they feel); 0 touches beside every hole"
        ),
    )
    reference_band_mm: float = Field(
        1.5,
        gt=0,
        le=20,
        description=(
            "A rim height an attempt felt at the hole within this of the touch beside it"
            " is the attempt's depth reference (the arm's pose-dependent error and the"
            " plate's tilt over offset_mm separate the two); farther, the touch beside"
            " stands"
        ),
    )
    offset_mm: float = Field(
        12.0,
        gt=0,
        le=200,
        description=(
            "Distance from the hole's edge to the touch point, clear of every detected"
            " hole by as much: more than half the held plug's width with its housing"
        ),
    )


class InsertionConfig(Section):
    """The insertion attempt and its retries."""

    n_id: int = Field(2, ge=1, le=MAX_N_ID, description="Holes tried, best first")
    n_se2: int = Field(
        2,
        ge=1,
        le=MAX_N_SE2,
        description="Yaw hypotheses tried per hole (at most 4 with scoring.yaw_candidates rect4)",
    )
    approach_height_mm: float = Field(
        3.0,
        gt=0,
        le=200,
        description=(
            "Height above a touched plate for the approach; above a plate height only"
            " perceived, the approach keeps plate_clearance_mm"
        ),
    )
    plate_height_sigma_mm: float = Field(
        3.0,
        gt=0,
        le=100,
        description=(
            "1-sigma error of perception's plate height (depth scale, hand-eye calibration;"
            " measure it for your cell). Position-controlled moves stay clearance_sigmas of"
            " it above a perceived plate; the rest of the way down is the force-guarded"
            " descent"
        ),
    )
    clearance_sigmas: float = Field(
        4.0,
        ge=1,
        le=20,
        description="Clearance above a perceived plate, in plate_height_sigma_mm",
    )
    contact_force_n: float = Field(1.0, gt=0, le=100)
    approach_speed_mm_s: float = Field(
        2.0, gt=0, le=100, description="Descent speed before contact"
    )
    contact_search_depth_mm: float = Field(
        8.0, gt=0, le=200, description="Descent below the approach with no contact fails"
    )
    insertion_depth_mm: float = Field(
        1.0,
        gt=0,
        le=100,
        description=(
            "Drop below the contact height that means the peg entered an opening (the"
            " spiral stops; seating and verification follow)"
        ),
    )
    surface_margin_mm: float = Field(
        3.0,
        ge=0,
        le=100,
        description=(
            "How far the plate may lie below its height estimated from the depth camera: a"
            " descent without contact counts as entering the hole only once it is this much"
            " deeper than insertion_depth_mm below the estimate"
        ),
    )
    contact_force_tolerance_n: float = Field(
        0.2, gt=0, le=50, description="Band around contact_force_n that counts as settled"
    )
    contact_settle_s: float = Field(
        0.1, gt=0, le=10, description="Time in the band before contact succeeds"
    )
    contact_settle_timeout_s: float = Field(
        2.0, gt=0, le=60, description="Contact that does not settle this long fails"
    )
    retract_height_mm: float = Field(
        40.0, gt=0, le=500, description="Retract to this height above the hole"
    )
    touch: TouchConfig = TouchConfig()
    spiral: SpiralConfig = SpiralConfig()
    belief: BeliefConfig = BeliefConfig()

    @property
    def plate_clearance_mm(self) -> float:
        """How far above a perceived plate height position-controlled moves stop.

        Returns:
            ``clearance_sigmas * plate_height_sigma_mm``, at least ``approach_height_mm``.
        """
        return max(self.approach_height_mm, self.clearance_sigmas * self.plate_height_sigma_mm)

    seat: SeatConfig = SeatConfig()
    wiggle: WiggleConfig = WiggleConfig()

    @model_validator(mode="after")
    def _reseat_lift_keeps_the_plug_in(self) -> InsertionConfig:
        if self.seat.reseat_lift_mm >= self.insertion_depth_mm:
            raise ValueError(
                f"seat.reseat_lift_mm ({self.seat.reseat_lift_mm} mm) must be below "
                f"insertion_depth_mm ({self.insertion_depth_mm} mm): the re-seat's lift "
                "keeps an entered plug inside the opening"
            )
        return self


class AdmittanceConfig(Section):
    """Stiffness law along the tool axis: upward speed v = (F_measured - F_desired) / damping."""

    damping_n_s_per_mm: float = Field(0.5, gt=0, le=1e4)
    max_speed_mm_s: float = Field(5.0, gt=0, le=100)


class WorkspaceConfig(Section):
    """Axis-aligned box of allowed tool positions in the world frame (mm)."""

    min_mm: tuple[Coordinate, Coordinate, Coordinate] = (-600.0, -600.0, 0.0)
    max_mm: tuple[Coordinate, Coordinate, Coordinate] = (600.0, 600.0, 800.0)

    @model_validator(mode="after")
    def _ordered(self) -> WorkspaceConfig:
        if any(lo >= hi for lo, hi in zip(self.min_mm, self.max_mm, strict=True)):
            raise ValueError("every min_mm entry must be smaller than the max_mm entry")
        return self


class TransitConfig(Section):
    """Trajectory limits of moves that stay clear of every surface the cell may hold.

    A position-controlled move whose start and target both lie above the highest plate
    perception reported by ``insertion.plate_clearance_mm`` plus its braking distance at
    these limits (the camera's views, the moves between them) never comes near a plate
    within that clearance, so it runs at these limits instead of ``motion``'s; a plate
    higher still meets a move at ``motion``'s speeds at most. Every move nearer the plate
    keeps ``motion``'s, and the last millimetres are the force-guarded descents.
    """

    enabled: bool = Field(True, description="Use these limits for moves clear of the plate")
    max_velocity_mm_s: float = Field(
        200.0,
        ge=0.1,
        le=5000,
        description=(
            "Top speed of a transit move: 1.42 mm per 7.1 ms cycle of a Q-type controller,"
            " within the MELFA real-time link's default cell.robot.max_step_mm (1.5 mm)"
        ),
    )
    max_acceleration_mm_s2: float = Field(2500.0, ge=1, le=1e5)
    max_jerk_mm_s3: float = Field(25000.0, ge=10, le=1e7)
    max_angular_velocity_rad_s: float = Field(3.0, ge=1e-3, le=20)
    max_angular_acceleration_rad_s2: float = Field(15.0, ge=1e-2, le=1000)
    max_angular_jerk_rad_s3: float = Field(150.0, ge=0.1, le=1e5)


class MotionConfig(Section):
    """Trajectory limits (ruckig), control law and tolerances."""

    max_velocity_mm_s: float = Field(150.0, ge=0.1, le=5000)
    max_acceleration_mm_s2: float = Field(1000.0, ge=1, le=1e5)
    max_jerk_mm_s3: float = Field(10000.0, ge=10, le=1e7)
    max_angular_velocity_rad_s: float = Field(1.5, ge=1e-3, le=20)
    max_angular_acceleration_rad_s2: float = Field(8.0, ge=1e-2, le=1000)
    max_angular_jerk_rad_s3: float = Field(80.0, ge=0.1, le=1e5)
    position_tolerance_mm: float = Field(0.05, gt=0, le=10)
    angle_tolerance_deg: float = Field(0.1, gt=0, le=10)
    settle_timeout_s: float = Field(
        0.5,
        gt=0,
        le=60,
        description="A move still out of tolerance this long after its trajectory fails",
    )
    max_primitive_s: float = Field(
        300.0,
        gt=0,
        le=86_400,
        description="Longest any motion primitive (a move, a descent, a search, a push) may "
        "run: the loop then stops it as a safety fault; a move across motion.workspace at "
        "max_velocity_mm_s must fit in it",
    )
    realtime_priority: int = Field(
        0, ge=0, le=99, description="SCHED_FIFO priority of the wall-time loop thread (0 = normal)"
    )
    control_process: bool = Field(
        True,
        description=(
            "Real cell: run the control loop in a process of its own that opens the arm and "
            "the force-torque sensor, so perception and scoring cannot hold it up"
        ),
    )
    admittance: AdmittanceConfig = AdmittanceConfig()
    workspace: WorkspaceConfig = WorkspaceConfig()
    transit: TransitConfig = TransitConfig()

    @model_validator(mode="after")
    def _crossing_fits(self) -> MotionConfig:
        # Cruise time alone, a lower bound: refused, the settings could not even cross the
        # workspace within the primitive bound (the run would crawl for hours instead).
        low, high = np.array(self.workspace.min_mm), np.array(self.workspace.max_mm)
        diagonal = float(np.linalg.norm(high - low))
        crossing = diagonal / self.max_velocity_mm_s
        if crossing > self.max_primitive_s:
            raise ValueError(
                f"max_velocity_mm_s {self.max_velocity_mm_s:g} takes {crossing:.0f} s to cross "
                f"motion.workspace ({diagonal:.0f} mm), more than max_primitive_s "
                f"{self.max_primitive_s:g} s: raise max_velocity_mm_s to at least "
                f"{diagonal / self.max_primitive_s:.1f} or max_primitive_s"
            )
        return self


class SafetyConfig(Section):
    """Limits that halt motion."""

    max_force_n: float = Field(15.0, gt=0, le=500)
    max_torque_nm: float = Field(1.5, gt=0, le=50)
    backoff_factor: float = Field(
        2.0,
        ge=1.0,
        le=10.0,
        description="While backing off (retract, stop) force and torque may reach this "
        "multiple of their limits: a jammed peg can be pulled out, a collision still stops",
    )
    stale_periods: int = Field(
        5, ge=1, le=1000, description="Missing sensor periods before data is stale"
    )
    frozen_samples: int = Field(
        50,
        ge=0,
        le=100_000,
        description="Bit-identical consecutive F/T samples after which the data counts as "
        "frozen (a live sensor's noise always moves some axis); 0 disables the check",
    )


SEAT_SAFETY_SHARE = 0.8
"""Largest share of ``safety.max_force_n`` the seating push may ask for."""


RFT_MODELS = (
    "RFT40-SA01",
    "RFT60-HA01",
    "RFT64-SB01",
    "RFT64-6A01",
    "RFT80-6A01",
    "RFT80-6A02",
    "RFT80-6A03",
)
"""Robotous RFT models the driver knows the scale factors of
(:data:`bt_insert.drivers.rft_protocol.MODEL_SCALES`; a test keeps the two in step)."""


CAN_LOG_SUFFIXES = (".asc", ".blf", ".log", ".csv")
"""CAN log formats ``cell.ft.log`` may name: python-can's ``can.Logger`` writers."""


DEFAULT_CAN_BITRATE = 1_000_000
"""The Robotous RFT's CAN bit rate out of the box."""
SensorVector = tuple[
    Annotated[float, Field(ge=-1000, le=1000)],
    Annotated[float, Field(ge=-1000, le=1000)],
    Annotated[float, Field(ge=-1000, le=1000)],
]


class PayloadConfig(Section):
    """What hangs on the force-torque sensor (``bt-insert cell ft-calibrate`` measures it)."""

    mass_kg: float = Field(0.0, ge=0, le=50, description="Gripper, fingers and peg")
    cog_mm: SensorVector = Field(
        (0.0, 0.0, 0.0), description="Centre of gravity in the sensor frame"
    )


class OffsetConfig(Section):
    """The sensor's reading without any load, removed while no tare was taken."""

    force_n: SensorVector = (0.0, 0.0, 0.0)
    torque_nm: SensorVector = (0.0, 0.0, 0.0)


class FTSensorConfig(Section):
    """Robotous RFT sensor on CAN (the simulated cell uses the same driver on a virtual bus).

    ``interface`` and ``channel`` left unset fall back to python-can's own configuration
    (``can.rc``, ``$CAN_INTERFACE`` / ``$CAN_CHANNEL``, ``~/.canrc``), as ``can.Bus()`` does.
    ``log`` records every frame on the bus with ``can.Logger``; the suffix picks the format
    (``.asc``, ``.blf``, ``.log``, ``.csv``).
    """

    interface: str | None = Field(None, description="python-can interface; None: python-can config")
    channel: str | None = Field(None, description="python-can channel; None: python-can config")
    log: Path | None = Field(None, description="Record the bus to this file (.asc .blf .log .csv)")
    bitrate: int | None = Field(
        None,
        gt=0,
        le=8_000_000,
        description=(
            "CAN bit rate; None: python-can's configured bitrate, else "
            f"{DEFAULT_CAN_BITRATE} (the RFT's)"
        ),
    )
    model: str = "RFT64-6A01"
    host_id: int = Field(0x64, ge=0, le=0x7FF)
    data_ids: tuple[int, int] = (0x01, 0x02)
    rate_hz: int = 1000
    history: int = Field(2000, ge=1, le=1_000_000)
    reply_timeout_s: float = Field(
        0.1, gt=0, le=10, description="Wait for a command reply (wall time)"
    )
    tare: Literal["auto", "off"] = Field(
        "auto",
        description=(
            "auto: tare at rest in free space before the run, the plate touch and each"
            " contact; off: never (an external compensation, or cell.ft.offset)"
        ),
    )
    tare_settle_s: float = Field(
        0.1, ge=0, le=10, description="Wait after the arm stopped before a tare"
    )
    tare_window_s: float = Field(
        0.1, gt=0, le=10, description="Samples averaged before and checked after a tare"
    )
    tare_max_residual_n: float = Field(
        0.3, gt=0, le=50, description="Largest mean force (any axis) left after a tare"
    )
    tare_max_residual_nm: float = Field(
        0.03, gt=0, le=5, description="Largest mean torque (any axis) left after a tare"
    )
    tare_max_noise_n: float = Field(
        0.15, gt=0, le=50, description="Largest force standard deviation after a tare (still)"
    )
    tare_max_noise_nm: float = Field(
        0.01, gt=0, le=5, description="Largest torque standard deviation after a tare (still)"
    )
    tare_max_change_n: float | None = Field(
        1.0,
        gt=0,
        le=500,
        description=(
            "Largest force a tare may remove beyond the previous one, plus"
            " tare_max_drift_n_per_min per minute since (more is a load: something touches"
            " the tool); None: no check"
        ),
    )
    tare_max_drift_n_per_min: float = Field(
        1.0,
        ge=0,
        le=100,
        description=(
            "Drift a later tare may remove per minute since the previous one, on top of"
            " tare_max_change_n (five times the 0.2 N/min of a warming sensor)"
        ),
    )
    payload: PayloadConfig = PayloadConfig()
    offset: OffsetConfig = OffsetConfig()
    T_tool_sensor: list[list[float]] = Field(
        default_factory=lambda: np.eye(4).tolist(),
        description="Sensor frame in the tool frame (mm): the wrench is moved to the tool point",
    )

    @field_validator("T_tool_sensor")
    @classmethod
    def _sensor_rigid(cls, value: list[list[float]]) -> list[list[float]]:
        check_transform(value, "T_tool_sensor")
        return value

    def sensor_model(self) -> SensorModel:
        """The payload, offsets and sensor-to-tool transform as a :class:`SensorModel`."""
        return SensorModel(
            payload=Payload(
                mass_kg=self.payload.mass_kg,
                cog_mm=self.payload.cog_mm,
                force_offset_n=self.offset.force_n,
                torque_offset_nm=self.offset.torque_nm,
            ),
            T_tool_sensor=np.asarray(self.T_tool_sensor, dtype=float),
        )

    @field_validator("log")
    @classmethod
    def _log_format(cls, value: Path | None) -> Path | None:
        if value is not None and value.suffix.lower() not in CAN_LOG_SUFFIXES:
            raise ValueError(
                f"unknown CAN log format {value.suffix!r}; use one of {CAN_LOG_SUFFIXES}"
            )
        return value

    @field_validator("rate_hz")
    @classmethod
    def _known_rate(cls, value: int) -> int:
        allowed = (10, 20, 50, 100, 200, 333, 500, 1000)
        if value not in allowed:
            raise ValueError(f"rate_hz must be one of {allowed}")
        return value

    @field_validator("model", mode="before")
    @classmethod
    def _known_model(cls, value: object) -> object:
        # Model names are case-insensitive, as on the sensor's label and in its manual.
        if isinstance(value, str):
            value = value.strip().upper()
        if value not in RFT_MODELS:
            raise ValueError(f"unknown RFT model; known models: {', '.join(RFT_MODELS)}")
        return value

    @field_validator("data_ids")
    @classmethod
    def _distinct_ids(cls, value: tuple[int, int]) -> tuple[int, int]:
        if value[0] == value[1] or not all(0 <= can_id <= 0x7FF for can_id in value):
            raise ValueError("data_ids must be two different 11-bit CAN ids")
        return value


def _identity() -> list[list[float]]:
    return np.eye(4).tolist()


def _default_hand_eye() -> list[list[float]]:
    # Camera 60 mm behind the tool centre point along tool -x, 80 mm up the tool axis,
    # looking along the tool axis: a wrist camera beside the gripper.
    return [
        [1.0, 0.0, 0.0, -60.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, -80.0],
        [0.0, 0.0, 0.0, 1.0],
    ]


# Controller cycle of MELFA real-time external control, by controller type.
MELFA_CYCLE_S = {"R": 0.0035, "D": 0.0035, "Q": 0.0071}


class RobotDriverConfig(Section):
    """MELFA real-time external control (Mxt) over UDP."""

    driver: Literal["melfa"] = "melfa"
    address: str = Field(default="192.168.0.20", description="Robot controller IP address")
    port: int = Field(default=10000, ge=1, le=65535, description="Controller's Mxt UDP port")
    pc_address: str = Field(
        default="192.168.0.2", description="This PC's IP (ENET:...); the UDP socket binds to it"
    )
    local_port: int = Field(default=0, ge=0, le=65535, description="UDP port here; 0 = any")
    controller: Literal["R", "D", "Q"] = Field(default="D", description="R/D 3.5 ms, Q 7.1 ms")
    max_step_mm: float = Field(
        default=1.5, gt=0, le=50, description="Largest translation per cycle"
    )
    max_step_deg: float = Field(default=1.0, gt=0, le=30, description="Largest rotation per cycle")
    timeout_periods: int = Field(
        default=2, ge=1, le=1000, description="Cycles without reply -> fault"
    )
    reply_window_periods: float = Field(
        default=1.0, gt=0, le=100, description="Wait for each reply"
    )
    connect_timeout_s: float = Field(
        default=2.0, gt=0, le=600, description="Wait for the handshake"
    )
    filter_ms: int = Field(default=10, ge=0, le=1000, description="Mxt filter time constant")
    T_world_base: list[list[float]] = Field(default_factory=_identity)

    @field_validator("address", "pc_address")
    @classmethod
    def _ip(cls, value: str) -> str:
        import ipaddress

        try:
            ipaddress.ip_address(value)
        except ValueError:
            raise ValueError(f"must be an IP address, got {value!r}") from None
        return value

    @field_validator("T_world_base")
    @classmethod
    def _rigid_base(cls, value: list[list[float]]) -> list[list[float]]:
        check_transform(value, "T_world_base")
        return value

    @property
    def cycle_time_s(self) -> float:
        """Control cycle of the configured controller type in seconds."""
        return MELFA_CYCLE_S[self.controller]


class CameraDriverConfig(Section):
    """Intel RealSense wrist camera (pyrealsense2, the ``realsense`` extra)."""

    driver: Literal["realsense"] = "realsense"
    serial: str | None = Field(default=None, description="Serial; None = the only device")
    width: int = Field(default=1280, gt=0, le=8192)
    height: int = Field(default=720, gt=0, le=8192)
    fps: int = Field(default=30, gt=0, le=1000)
    frame_timeout_s: float = Field(default=2.0, gt=0, le=60, description="Wait for one frame set")
    warmup_frames: int = Field(default=30, ge=0, le=1000, description="Dropped at start (exposure)")


class CorrectionsConfig(Section):
    """The cell's corrections from verified insertions (:mod:`bt_insert.corrections`)."""

    file: Path | None = Field(
        None,
        description=(
            "JSON file of the offsets verified insertions showed between perception's"
            " hole estimates and where the holes were; read at the start of a run, one"
            " sample added when it inserts. Delete it to reset. None: no corrections"
        ),
    )
    residual_sigma_mm: float = Field(
        0.6,
        gt=0,
        le=50,
        description=(
            "1-sigma per axis of the part of the localisation error that differs from"
            " hole to hole (the arm's pose-dependent error between them, the grasp,"
            " depth noise): what corrections cannot remove"
        ),
    )
    half_life_runs: float = Field(
        20.0, gt=0, le=1e6, description="A sample loses half its weight every this many runs"
    )
    max_age_days: float = Field(
        30.0, gt=0, le=3650, description="Samples older than this are left out"
    )
    max_samples: int = Field(50, ge=1, le=10_000, description="Most samples the file keeps")


class CellConfig(Section):
    """Which cell runs and how its devices are reached."""

    kind: Literal["sim", "real"] = "sim"
    cycle_time_s: float = Field(
        0.0035, ge=MIN_CYCLE_TIME_S, le=MAX_CYCLE_TIME_S, description="Robot control cycle"
    )
    T_tool_camera: list[list[float]] = Field(default_factory=_default_hand_eye)
    corrections: CorrectionsConfig = CorrectionsConfig()
    ft: FTSensorConfig = FTSensorConfig()
    robot: RobotDriverConfig = RobotDriverConfig()
    camera: CameraDriverConfig = CameraDriverConfig()

    @model_validator(mode="after")
    def _cycle_follows_controller(self) -> CellConfig:
        expected = self.robot.cycle_time_s
        if self.kind == "real" and not math.isclose(self.cycle_time_s, expected, abs_tol=1e-6):
            raise ValueError(
                f"cycle_time_s {self.cycle_time_s} does not match the {self.robot.controller}-type "
                f"controller cycle {expected} (robot.controller)"
            )
        return self

    @field_validator("T_tool_camera")
    @classmethod
    def _rigid(cls, value: list[list[float]]) -> list[list[float]]:
        check_transform(value, "T_tool_camera")
        return value

    @property
    def hand_eye(self) -> np.ndarray:
        """``T_tool_camera`` as a 4x4 array."""
        return np.asarray(self.T_tool_camera, dtype=float)


SIM_PRESETS = ("ideal", "realistic", "harsh")
"""Error presets of the simulated cell (:mod:`bt_insert.sim.errors`)."""


class SimErrorsConfig(Section):
    """Error sizes of the simulated cell; None keeps the preset's value.

    1 sigma per axis unless stated. Per session: hand-eye, robot accuracy, peg camera,
    depth scale and registration; per episode: grasp and the repeatability drift.
    """

    hand_eye_mm: float | None = Field(None, ge=0, le=50, description="Hand-eye translation error")
    hand_eye_deg: float | None = Field(None, ge=0, le=10, description="Hand-eye rotation error")
    robot_accuracy_mm: float | None = Field(
        None, ge=0, le=50, description="RMS of the arm's pose-dependent 3-D positioning error"
    )
    robot_accuracy_deg: float | None = Field(
        None, ge=0, le=10, description="RMS of the arm's pose-dependent 3-D orientation error"
    )
    robot_tcp_mm: float | None = Field(
        None,
        ge=0,
        le=10,
        description=(
            "RMS of the 3-D error of the tool centre point's calibration: fixed in the"
            " flange, it turns with the tool"
        ),
    )
    robot_repeatability_mm: float | None = Field(
        None, ge=0, le=5, description="+- band of the arm's repeatability (3 sigma)"
    )
    grasp_offset_mm: float | None = Field(
        None, ge=0, le=20, description="Peg offset in the gripper"
    )
    grasp_yaw_deg: float | None = Field(None, ge=0, le=45, description="Peg yaw in the gripper")
    grasp_tilt_deg: float | None = Field(None, ge=0, le=20, description="Peg tilt in the gripper")
    peg_camera_mm: float | None = Field(None, ge=0, le=20, description="Peg camera position error")
    peg_camera_deg: float | None = Field(None, ge=0, le=10, description="Peg camera rotation error")
    depth_disparity_px: float | None = Field(
        None, ge=0, le=5, description="Stereo disparity noise of the depth cameras (D435: 0.08 px)"
    )
    depth_scale: float | None = Field(None, ge=0, le=0.5, description="Relative depth scale error")
    registration_px: float | None = Field(
        None, ge=0, le=20, description="RGB-depth misregistration per image axis, pixels"
    )
    ft_offset_n: float | None = Field(
        None, ge=0, le=100, description="F/T sensor start-up force offset per axis"
    )
    ft_offset_nm: float | None = Field(
        None, ge=0, le=5, description="F/T sensor start-up torque offset per axis"
    )
    ft_drift_n_per_min: float | None = Field(
        None, ge=0, le=50, description="F/T sensor force drift rate (temperature)"
    )
    ft_drift_nm_per_min: float | None = Field(
        None, ge=0, le=5, description="F/T sensor torque drift rate"
    )
    ft_torque_noise_nm: float | None = Field(
        None, ge=0, le=1, description="F/T sensor torque noise per axis"
    )
    ft_payload_kg: float | None = Field(
        None, ge=0, le=20, description="Gripper and peg mass on the F/T sensor"
    )
    ft_payload_cog_mm: float | None = Field(
        None, ge=-500, le=500, description="Payload centre of gravity down the tool axis"
    )
    ft_payload_cog_lateral_mm: float | None = Field(
        None, ge=0, le=100, description="Payload centre of gravity off the axis (1 sigma)"
    )
    session_seed: int | None = Field(
        None,
        ge=0,
        le=2**63 - 1,
        description=(
            "Seed of the per-session errors (calibrations, robot accuracy); None uses"
            " sim.seed, so cells built with the same seed share a calibration"
        ),
    )


FAULT_KINDS: dict[str, str] = {
    "can_drop": "a CAN frame from the F/T sensor is lost",
    "can_corrupt": "a CAN frame arrives damaged: truncated, on an unknown id or with a bad echo",
    "can_reorder": "a CAN frame is held back and sent after the next one",
    "can_bus_error": "the CAN bus fails (bus-off) for duration_s: every send and receive raises",
    "ft_stale": "the F/T sensor stops sending for duration_s",
    "ft_frozen": "the F/T sensor repeats one sample for duration_s",
    "wrench_nan": "the F/T driver hands out a NaN wrench",
    "wrench_saturation": "a sample saturates the sensor's range (overload bits set)",
    "wrench_spike": "a sample carries a force spike of spike_n newtons",
    "melfa_lost": "a MELFA reply is lost",
    "melfa_late": "a MELFA reply arrives one cycle late",
    "melfa_short": "a truncated datagram precedes a MELFA reply",
    "melfa_wrong_counter": "a MELFA reply with another CCount precedes the proper one",
    "melfa_garbage": "a MELFA reply carries random bytes as its poses",
    "melfa_dropped_pose": "a MELFA reply reports the arm 30 mm lower than it is",
    "camera_missing": "a capture delivers no frame",
    "camera_empty_depth": "a capture's depth image has no valid pixel",
    "camera_invalid_depth": "a capture's depth image is noise below the camera's range",
    "scorer_timeout": "a scorer query times out",
    "scorer_error": "a scorer query raises (a bug in the scorer)",
    "worker_exception": "a background job (perception, scoring) raises",
}
"""Faults the simulated cell injects (``sim.faults.<kind>``), each with what it does."""

LASTING_FAULTS = ("can_bus_error", "ft_stale", "ft_frozen")
"""Faults that hold for ``duration_s`` once they strike; the others hit one opportunity."""


class FaultConfig(Section):
    """When and how often one kind of fault strikes.

    An *opportunity* is what the fault can hit: a CAN frame, a sensor sample, a robot
    reply, a camera capture, a scorer query, a background job, or for the lasting faults
    (:data:`LASTING_FAULTS`) a control cycle.
    """

    rate: float = Field(
        0.0, ge=0, le=1, description="Probability that an opportunity is hit; 0 disables the fault"
    )
    onset_s: float = Field(
        0.0, ge=0, le=86_400, description="Simulated seconds into the episode before it can strike"
    )
    count: int = Field(0, ge=0, le=1_000_000, description="Most hits per episode; 0: no limit")
    duration_s: float = Field(
        0.1, gt=0, le=3600, description="How long a lasting fault holds once it struck"
    )


class FaultsConfig(Section):
    """Seeded fault injection into the simulated cell (see :mod:`bt_insert.sim.faults`).

    Every kind of :data:`FAULT_KINDS` is a key with its own rate and onset. MELFA faults
    put the simulated arm behind the MELFA real-time emulator and the real driver.
    """

    seed: int | None = Field(
        None, ge=0, le=2**63 - 1, description="Seed of the fault draws; None uses sim.seed"
    )
    spike_n: float = Field(
        200.0, gt=0, le=10_000, description="Force added along the tool axis by a wrench spike"
    )
    can_drop: FaultConfig = FaultConfig()
    can_corrupt: FaultConfig = FaultConfig()
    can_reorder: FaultConfig = FaultConfig()
    can_bus_error: FaultConfig = FaultConfig()
    ft_stale: FaultConfig = FaultConfig()
    ft_frozen: FaultConfig = FaultConfig()
    wrench_nan: FaultConfig = FaultConfig()
    wrench_saturation: FaultConfig = FaultConfig()
    wrench_spike: FaultConfig = FaultConfig()
    melfa_lost: FaultConfig = FaultConfig()
    melfa_late: FaultConfig = FaultConfig()
    melfa_short: FaultConfig = FaultConfig()
    melfa_wrong_counter: FaultConfig = FaultConfig()
    melfa_garbage: FaultConfig = FaultConfig()
    melfa_dropped_pose: FaultConfig = FaultConfig()
    camera_missing: FaultConfig = FaultConfig()
    camera_empty_depth: FaultConfig = FaultConfig()
    camera_invalid_depth: FaultConfig = FaultConfig()
    scorer_timeout: FaultConfig = FaultConfig()
    scorer_error: FaultConfig = FaultConfig()
    worker_exception: FaultConfig = FaultConfig()

    def kind(self, name: str) -> FaultConfig:
        """The settings of one fault kind.

        Args:
            name: A key of :data:`FAULT_KINDS`.

        Returns:
            Its settings.
        """
        value = getattr(self, name)
        assert isinstance(value, FaultConfig)
        return value

    @property
    def active(self) -> list[str]:
        """The kinds with a non-zero rate, in :data:`FAULT_KINDS` order."""
        return [name for name in FAULT_KINDS if self.kind(name).rate > 0.0]

    @property
    def melfa(self) -> bool:
        """True when a MELFA fault is active: the arm then runs behind the emulated link."""
        return any(name.startswith("melfa_") for name in self.active)


class SimConfig(Section):
    """The simulated cell."""

    scene: str = Field("nuc-backpanel", description="Built-in scene name or a YAML file")
    peg: str = Field(
        "hdmi",
        description=(
            "The held peg: a peg of the scene file, or a hole's name (the plug that mates it,"
            " else its negative)"
        ),
    )
    seed: int = Field(0, ge=0, le=2**63 - 1)
    preset: Literal["ideal", "realistic", "harsh"] = Field(
        "realistic",
        description="Error sizes: ideal (none), realistic (a calibrated cell), harsh (2x)",
    )
    noise: Literal["none", "realistic", "harsh"] | None = Field(
        None, description="Camera sensor model; None: the preset's"
    )
    errors: SimErrorsConfig = SimErrorsConfig()
    contact_stiffness_n_per_mm: float = Field(40.0, gt=0, le=1e5)
    force_noise_n: float = Field(0.01, ge=0, le=10)
    peg_grasp_offset_mm: tuple[GraspOffset, GraspOffset] = Field(
        (0.0, 0.0), description="Nominal peg offset in the gripper; the drawn error adds to it"
    )
    peg_grasp_yaw_deg: float = Field(
        0.0, ge=-180, le=180, description="Nominal peg yaw in the gripper"
    )
    peg_grasp_tilt_deg: tuple[GraspTilt, GraspTilt] = Field(
        (0.0, 0.0), description="Nominal peg tilt about the tool's yaw-frame x and y axes"
    )
    lateral_stiffness_n_per_mm: float = Field(
        5.0, gt=0, le=1e4, description="Wrist compliance in x and y"
    )
    yaw_stiffness_nm_per_rad: float = Field(
        0.5, gt=0, le=1e3, description="Wrist compliance about the tool axis"
    )
    tilt_stiffness_nm_per_rad: float = Field(
        2.0, gt=0, le=1e3, description="Wrist compliance in tilt (straightening a tilted peg)"
    )
    friction_coefficient: float = Field(
        0.3, ge=0, lt=1, description="Coulomb friction of the peg on the plate and hole walls"
    )
    robot_max_step_mm: float = Field(
        10.0, gt=0, le=100, description="Largest setpoint jump per cycle"
    )
    record_trajectory: int = Field(
        0, ge=0, le=10_000_000, description="Applied setpoints kept for tests (0 = none)"
    )
    ft_rate_hz: int = Field(
        333,
        description=(
            "Output rate the simulated RFT sensor is set to (cell.ft.rate_hz is the real"
            " sensor's). Every CAN frame costs simulation time and the 3.5 ms loop reads one"
            " sample per cycle, so the simulation streams at 333 Hz by default."
        ),
    )
    faults: FaultsConfig = FaultsConfig()
    robot_link: Literal["direct", "melfa"] = Field(
        "direct",
        description=(
            "How the executive reaches the simulated arm: direct, or through the MELFA"
            " real-time driver and a loopback controller emulator (implied by a MELFA fault)"
        ),
    )
    ft_bus: Literal["lockstep", "virtual"] = Field(
        "lockstep",
        description=(
            "python-can interface between the simulated RFT sensor and the driver: lockstep"
            " hands each frame over in-process; virtual copies it like python-can's wire"
            " emulation (slower)"
        ),
    )

    @field_validator("ft_rate_hz")
    @classmethod
    def _known_rate(cls, value: int) -> int:
        return FTSensorConfig._known_rate(value)

    @model_validator(mode="after")
    def _bus_error_needs_lockstep(self) -> SimConfig:
        if self.faults.can_bus_error.rate > 0.0 and self.ft_bus != "lockstep":
            raise ValueError(
                "faults.can_bus_error needs ft_bus: lockstep (python-can's virtual bus "
                "cannot be failed)"
            )
        return self


class TreeConfig(Section):
    """Ticking of the behaviour tree."""

    tick_period_s: float = Field(
        0.035, ge=0.001, le=1.0, description="Time between ticks (10 control cycles)"
    )
    max_ticks: int = Field(200_000, ge=1, le=10_000_000)
    worker_threads: int = Field(1, ge=1, le=64)
    log_keyframe_every: int = Field(
        200,
        ge=1,
        le=1_000_000,
        description="Ticks between full snapshots in ticks.jsonl; deltas between",
    )


class Config(Section):
    """The whole configuration."""

    detection: DetectionConfig = DetectionConfig()
    views: ViewsConfig = ViewsConfig()
    scoring: ScoringConfig = ScoringConfig()
    insertion: InsertionConfig = InsertionConfig()
    motion: MotionConfig = MotionConfig()
    safety: SafetyConfig = SafetyConfig()
    cell: CellConfig = CellConfig()
    sim: SimConfig = SimConfig()
    tree: TreeConfig = TreeConfig()

    @model_validator(mode="after")
    def _yaw_hypotheses_exist(self) -> Config:
        available = YAW_CANDIDATE_COUNTS[self.scoring.yaw_candidates]
        if self.insertion.n_se2 > available:
            raise ValueError(
                f"insertion.n_se2 = {self.insertion.n_se2} exceeds the {available} yaw "
                f"hypotheses of scoring.yaw_candidates = {self.scoring.yaw_candidates}"
                + (" (use fine for more)" if self.scoring.yaw_candidates == "rect4" else "")
            )
        return self

    @model_validator(mode="after")
    def _contact_below_safety_limit(self) -> Config:
        pressing = self.insertion.contact_force_n + self.insertion.contact_force_tolerance_n
        if pressing >= self.safety.max_force_n:
            raise ValueError(
                f"insertion.contact_force_n + insertion.contact_force_tolerance_n = {pressing} N "
                f"must stay below safety.max_force_n = {self.safety.max_force_n} N"
            )
        return self

    @model_validator(mode="after")
    def _simulated_sensor_is_not_frozen(self) -> Config:
        if self.cell.kind == "sim" and self.sim.force_noise_n == 0 and self.safety.frozen_samples:
            raise ValueError(
                "sim.force_noise_n = 0 makes the simulated sensor repeat its samples exactly, "
                "which safety.frozen_samples reports as frozen data: give the sensor its "
                "noise or set safety.frozen_samples: 0"
            )
        return self

    @model_validator(mode="after")
    def _seat_below_safety(self) -> Config:
        # The force guard must never trip on the executive's own push: leave room for the
        # admittance overshoot and the lateral forces of the walls.
        limit = SEAT_SAFETY_SHARE * self.safety.max_force_n
        if self.insertion.seat.force_n > limit:
            raise ValueError(
                f"insertion.seat.force_n ({self.insertion.seat.force_n} N) must be at most "
                f"{SEAT_SAFETY_SHARE:.0%} of safety.max_force_n ({self.safety.max_force_n} N)"
            )
        return self

    @model_validator(mode="after")
    def _transit_within_robot_step(self) -> Config:
        # The real-time link refuses a setpoint further than max_step_mm from the previous
        # one: a transit move planned faster would stop the arm with a link fault.
        if self.cell.kind != "real" or not self.motion.transit.enabled:
            return self
        robot = self.cell.robot
        step = self.motion.transit.max_velocity_mm_s * robot.cycle_time_s
        if step > robot.max_step_mm:
            raise ValueError(
                f"motion.transit.max_velocity_mm_s = {self.motion.transit.max_velocity_mm_s:g}"
                f" mm/s moves {step:.2f} mm per {robot.cycle_time_s * 1000:g} ms cycle, more"
                f" than cell.robot.max_step_mm = {robot.max_step_mm:g} mm"
            )
        return self

    @property
    def cycles_per_tick(self) -> int:
        """Control cycles run between two ticks in lockstep time."""
        return max(1, round(self.tree.tick_period_s / self.cell.cycle_time_s))

    @property
    def angle_tolerance_rad(self) -> float:
        """``motion.angle_tolerance_deg`` in radians."""
        return math.radians(self.motion.angle_tolerance_deg)


def format_validation_error(error: ValidationError, source: str) -> str:
    """Turns a pydantic error into ``source: key.path: reason`` lines.

    Args:
        error: The validation error.
        source: File name or other origin to prefix.

    Returns:
        One line per problem.
    """
    lines = []
    for item in error.errors():
        path = ".".join(str(part) for part in item["loc"]) or "(top level)"
        lines.append(f"{source}: {path}: {item['msg']}")
    return "\n".join(lines)


def config_from_dict(data: dict[str, Any] | None, source: str = "<config>") -> Config:
    """Validates a mapping into a :class:`Config`.

    Args:
        data: Parsed YAML mapping (None means all defaults).
        source: Origin used in error messages.

    Returns:
        The configuration.

    Raises:
        ConfigError: Naming the key path and the reason.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: top level must be a mapping, got {type(data).__name__}")
    try:
        return Config.model_validate(data)
    except ValidationError as error:
        raise ConfigError(format_validation_error(error, source)) from None


def load_config(path: str | Path | None) -> Config:
    """Loads a YAML configuration file (C parser, repeated keys rejected, size bounded).

    Args:
        path: File to read; None gives the defaults.

    Returns:
        The configuration.

    Raises:
        ConfigError: If the file is missing, too large, not UTF-8, not YAML, repeats a
            key, or fails validation; the message names the file and the key path.
    """
    if path is None:
        return Config()
    file = Path(path)
    try:
        data = load_yaml(file, max_bytes=MAX_CONFIG_BYTES)
    except InputError as error:
        raise ConfigError(str(error)) from None
    config = config_from_dict(data, str(file))
    try:
        resolve_relative_paths(config, file.resolve().parent)
    except ValidationError as error:
        raise ConfigError(format_validation_error(error, str(file))) from None
    return config


_SCENE_SUFFIXES = (".yaml", ".yml")


def resolve_relative_paths(section: BaseModel, folder: Path) -> None:
    """Makes every relative file path of a configuration relative to ``folder``, in place.

    A configuration file's paths mean the file's own folder, wherever the command runs:
    every ``Path`` setting, ``sim.scene`` when it names a YAML file, and
    ``scoring.vlm.model_path`` when it names a folder that exists there (otherwise it is a
    Hugging Face repo id).

    Args:
        section: The configuration or one of its sections.
        folder: The folder of the file the configuration came from.
    """
    for name in type(section).model_fields:
        value = getattr(section, name)
        if isinstance(value, BaseModel):
            resolve_relative_paths(value, folder)
        elif isinstance(value, Path) and not value.is_absolute():
            setattr(section, name, folder / value)
    if isinstance(section, SimConfig):
        scene = Path(section.scene)
        if scene.suffix in _SCENE_SUFFIXES and not scene.is_absolute():
            section.scene = str(folder / scene)
    if isinstance(section, VLMConfig):
        model = Path(section.model_path)
        if not model.is_absolute() and (folder / model).is_dir():
            section.model_path = str(folder / model)


def with_overrides(config: Config, overrides: dict[str, Any], source: str = "<override>") -> Config:
    """Returns a copy of ``config`` with dotted-key overrides applied and revalidated.

    Args:
        config: Base configuration.
        overrides: Mapping such as ``{"sim.seed": 3, "scoring.scorer": "vlm"}``.
        source: Origin used in error messages.

    Returns:
        The new configuration.

    Raises:
        ConfigError: If a key does not exist or a value is invalid.
    """
    data = config.model_dump(mode="json")
    for dotted, value in overrides.items():
        node = data
        parts = dotted.split(".")
        for part in parts[:-1]:
            if not isinstance(node, dict) or part not in node:
                raise ConfigError(f"{source}: {dotted}: no such key")
            node = node[part]
        if not isinstance(node, dict) or parts[-1] not in node:
            raise ConfigError(f"{source}: {dotted}: no such key")
        node[parts[-1]] = value
    return config_from_dict(data, source)


def dump_config(config: Config) -> str:
    """Serialises a configuration as YAML.

    Args:
        config: The configuration.

    Returns:
        YAML text that :func:`load_config` reads back to an equal configuration.
    """
    return yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False)


SPEED_FIELD_SUFFIXES = ("speed_mm_s", "_velocity_mm_s", "_velocity_rad_s", "_mm_s2", "_rad_s2")
"""Configuration fields that are a speed or an acceleration limit (``--speed`` scales them)."""


def _speed_keys(section: BaseModel, prefix: str) -> list[tuple[str, float]]:
    keys: list[tuple[str, float]] = []
    for name in type(section).model_fields:
        value = getattr(section, name)
        if isinstance(value, BaseModel):
            keys += _speed_keys(value, f"{prefix}{name}.")
        elif isinstance(value, float) and name.endswith(SPEED_FIELD_SUFFIXES):
            keys.append((f"{prefix}{name}", value))
    return keys


def with_speed_fraction(config: Config, fraction: float) -> Config:
    """The configuration with every speed and acceleration limit scaled, for first runs.

    Scales the motion limits (``motion.max_velocity_mm_s``, ``max_acceleration_mm_s2``,
    their angular twins) and every speed of the insertion steps (approach, spiral,
    seating, wiggle, touch, admittance), so the arm does everything it will do, slower.
    Jerk limits, forces and timeouts are unchanged.

    Args:
        config: Full configuration.
        fraction: In (0, 1].

    Returns:
        The scaled configuration.

    Raises:
        ConfigError: If ``fraction`` is out of range or a scaled value leaves its bounds
            (the message names the key).
    """
    if not (math.isfinite(fraction) and 0.0 < fraction <= 1.0):
        raise ConfigError(f"--speed: expected a fraction in (0, 1], got {fraction}")
    scaled = {key: value * fraction for key, value in _speed_keys(config, "")}
    return with_overrides(config, scaled, source=f"--speed {fraction}")
