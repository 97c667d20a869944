"""Every setting of the trousers-dressing baseline in one place (paper values where the paper gives them)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

FlowMethod = Literal["farneback", "dis"]
FEATURES: tuple[str, ...] = ("Fm", "Fr", "Fl")


@dataclass(frozen=True)
class FlowConfig:
    """Dense optical flow and the clothing segmentation.

    Attributes:
        method: ``farneback`` (the paper's) or ``dis`` (OpenCV's DIS, ultrafast preset).
        grid_px: flow vectors are sampled every ``grid_px`` pixels of a 640-pixel-wide image (scaled with the
            image width) for the features.
        min_flow_px: flows shorter than this (per 640-pixel width) count as no motion.
        max_flow_quantile: flows above this quantile of the clothing region's magnitudes are dropped (outliers).
        segment: ``grabcut`` (GrabCut seeded from the leg model, colour unlike skin and large flow) or ``seeds``
            (the seeds alone, no graph cut).
        segment_width_px: GrabCut runs at this image width (the mask is scaled back).
        grabcut_iterations: GrabCut iterations.
        seed_flow_px: flow above this (per 640-pixel width) outside the legs seeds the clothing.
    """

    method: FlowMethod = "dis"
    grid_px: int = 8
    min_flow_px: float = 0.8
    max_flow_quantile: float = 0.98
    segment: Literal["grabcut", "seeds"] = "grabcut"
    segment_width_px: int = 160
    grabcut_iterations: int = 1
    seed_flow_px: float = 2.0


@dataclass(frozen=True)
class FeatureConfig:
    """The three flow features.

    Attributes:
        fm_bins: bins of the magnitude histogram over ``[0, fm_max]`` (magnitudes divided by their mean).
        fm_max: upper edge of the magnitude histogram.
        fr_pairs: random flow pairs voted into ``Fr``.
        fr_bins: bins of (distance, angle to the joining vector, angle between the flows).
        fr_max_distance: distances are divided by the square root of the clothing area and clipped here.
        fl_regions: at most this many dense local flow regions (RANSAC).
        fl_iterations: RANSAC hypotheses per region.
        fl_inlier_angle_rad: a flow is an inlier of a hypothesis within this angle ...
        fl_inlier_ratio: ... and within this relative magnitude.
        fl_min_area: a region smaller than this share of the clothing region ends the search.
        fl_direction_bins: bins of the direction from a region to the clothing centre.
        min_vectors: fewer valid flow vectors than this in the clothing region means "no flow".
        seed: the random generator's seed (pairs, hypotheses), fixed so a frame pair always gives the same features.
    """

    fm_bins: int = 12
    fm_max: float = 3.0
    fr_pairs: int = 400
    fr_bins: tuple[int, int, int] = (4, 6, 6)
    fr_max_distance: float = 1.5
    fl_regions: int = 4
    fl_iterations: int = 24
    fl_inlier_angle_rad: float = 0.35
    fl_inlier_ratio: float = 0.4
    fl_min_area: float = 0.04
    fl_direction_bins: int = 8
    min_vectors: int = 12
    seed: int = 0


@dataclass(frozen=True)
class MatchConfig:
    """Database matching and the transition model.

    Attributes:
        weights: weight of each feature's similarity (``Fm``, ``Fr``, ``Fl``); a feature left out has weight 0.
        top_k: a state's score is the mean of its ``top_k`` best-matching database entries.
        transitions: restrict each step's candidates to the current state's successors.
        confirm_frames: a new state must win this many consecutive frames before the estimate switches to it.
    """

    weights: dict[str, float] = field(default_factory=lambda: {"Fm": 1.0, "Fr": 1.0, "Fl": 1.0})
    top_k: int = 3
    transitions: bool = True
    confirm_frames: int = 2


@dataclass(frozen=True)
class LegConfig:
    """Legs from depth.

    Attributes:
        normal_window_px: side of the neighbourhood whose PCA gives a pixel's normal.
        depth_step_m: neighbouring pixels join a region when their depths differ less than this ...
        normal_angle_rad: ... and their normals less than this (first region growing: whole legs).
        knee_normal_angle_rad: the tighter normal threshold of the second region growing (splits at the kneecap).
        min_region_px: smaller regions are ignored.
        min_leg_length_m: a leg region is at least this long.
    """

    normal_window_px: int = 5
    depth_step_m: float = 0.01
    normal_angle_rad: float = 0.6
    knee_normal_angle_rad: float = 0.12
    min_region_px: int = 60
    min_leg_length_m: float = 0.25


@dataclass(frozen=True)
class TrajectoryConfig:
    """The end-effector trajectory.

    Attributes:
        anchors: anchor points between the kneecap and the toe (the paper: 10).
        heel_clearance_m: the rim keeps this much room behind the heel and in front of the toe.
        knee_clearance_m: the rim's centre passes the knee this far in front of the joint (room for the kneecap).
        below_foot_m: the start lies this far under the lowest point of the foot.
        speed_mps: gripper speed.
        thigh_per_shin: thigh length over shin length (anthropometric; the thigh is seen end-on).
    """

    anchors: int = 10
    heel_clearance_m: float = 0.03
    knee_clearance_m: float = 0.03
    below_foot_m: float = 0.05
    speed_mps: float = 0.25
    thigh_per_shin: float = 1.05


@dataclass(frozen=True)
class RecoveryConfig:
    """Failure detection and recovery.

    Attributes:
        enabled: recover at all.
        max_retries: repeats of one segment before giving up.
        force_threshold_n: a wrist force above this is a failure (secondary signal; ``inf`` turns it off).
        use_vision: the state estimator's failure states trigger recovery.
    """

    enabled: bool = True
    max_retries: int = 2
    force_threshold_n: float = float("inf")
    use_vision: bool = True


@dataclass(frozen=True)
class TrousersConfig:
    """The whole baseline."""

    flow: FlowConfig = field(default_factory=FlowConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    match: MatchConfig = field(default_factory=MatchConfig)
    legs: LegConfig = field(default_factory=LegConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
