"""Settings of the stretching policy and of the oracle perception, read from ``configs/manipulation/*.yaml``.

The shipped values live in one file, ``configs/manipulation/stretching.yaml`` (installed as
``cml.configs/manipulation/stretching.yaml``); :func:`load_config` reads it (or another file) and applies overrides.
The dataclass defaults below are only the fallback for keys a file leaves out.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from cml.data.tables import NUM_LANDMARKS

ORDERINGS: tuple[str, ...] = ("paper", "gain")
STRETCHES: tuple[str, ...] = ("random", "directed")
PLACE_MOTIONS: tuple[str, ...] = ("box", "arc")


@dataclass(frozen=True)
class StretchConfig:
    """The policy's settings (lengths in metres on the table plane, uncertainties in m²).

    Attributes:
        camera: the robot camera the analysis warps to the virtual view.
        view_size_px: side of the square virtual top-down view.
        view_px_per_m: its scale on the table plane.
        plane_z_m: height of the plane the garment lies on (table + half the cloth thickness).
        segment_threshold: RGB distance (0-441) from the table colour above which a view pixel is garment.
        min_area_m2: a garment seen smaller than this is lost (the episode stops).
        landmark_weights: (8,) per-landmark weights of the uncertainty ``U_i = w_i * lambda_max(cov_i)``.
        landmark_limit_m2: a landmark is certain when ``U_i`` is below this.
        network_rotations_deg: the trained network also sees the view turned by these angles about the garment
            box's centre; each landmark's covariance gains the spread of those estimates about the unturned one
            (:class:`~cml.robot.manipulation.analysis.OnnxPerception`); empty: one view.
        class_limit: the category is certain when its probability is at least this.
        off_cloth_m: a landmark seen farther than this from the garment's segmented region is not certain (a
            landmark is a point of the cloth); 0: not checked.
        tolerance_m: a landmark is at its template position when its distance to the aligned template is within
            this (success: every relevant landmark is).
        place_tolerance_m: the policy's own, stricter tolerance: it treats a certain landmark as placed, and
            believes in success, only within this (a margin against stopping on noisy landmarks).
        pull_m: the stochastic-stretching pull.
        min_pull_m: commands shorter than this are refused.
        max_pull_m: placements longer than this are shortened to it; commands longer are refused.
        lift_m: the lowest carry height of a landmark placement.
        lift_per_m: a placement carries ``max(lift_m, lift_per_m * distance)`` high (capped by the workspace's
            ``max_lift_m``): a flap lying folded over has to swing over its fold line, as high as it is long.
        stretch_lift_m: the carry height of a stretching pull (low: the pull drags the garment over the table).
        place_motion: how a placement carries the landmark: ``"box"`` (up, across, down) or ``"arc"`` (a
            half-ellipse through the carry height, the flip of a flap over its fold line, which keeps the grasped
            point at its distance from the fold; see :meth:`cml.robot.sim.world.GarmentWorld.pick_place`).
        grasp_inset_m: a stretching pull grasps this far inside the outline (towards the centre).
        edge_margin_m: pulls are shortened to end this far inside the workspace box.
        max_steps: step limit (manipulations per episode).
        stall_steps: stop after this many steps without progress.
        progress_m: an improvement of the policy's score smaller than this is no progress.
        ordering: ``"paper"`` (place the most certain misplaced landmark) or ``"gain"`` (place the landmark whose
            placement, after re-aligning the template, leaves the smallest total error).
        robust_alignment: align the template leaving out the one landmark that fits worst (see
            :func:`cml.robot.manipulation.templates.align_template`).
        skip_failed_placements: do not place again a landmark whose last placement did not move it (a
            grasp that takes the layer above it); stretch instead.
        recentre: when the aligned template reaches outside the workspace, first drag the garment back to the
            middle by the cloth point nearest its centre.
        placement_gain: with ``skip_failed_placements``, a placement failed when the landmark's error fell by less
            than this share.
        stretch: ``"random"`` (paper: a random contour vertex) or ``"directed"`` (the contour vertex nearest to
            where the aligned template puts the uncertain landmarks, pulled away from the centre).
        pair_placement: place with both hands: while one gripper places the chosen landmark, the other takes the
            certain landmark with the largest error (one already in place: held, slid to its target) to its
            aligned target in the same motion, so the placement does not drag it off.
        pair_min_distance_m: the two landmarks of a pair placement, and the grippers along the planned carries,
            stay at least this far apart (otherwise one hand places).
        pair_anchor_deg: when the partner would be carried within this angle of the placed landmark's pull (both
            hands pulling the same way slide the whole garment), the other hand instead holds still the certain
            landmark farthest behind the pull, so the pull stretches the cloth between them; 0 turns this off.
        recentre_blocked_only: recentre only when a misplaced landmark's aligned target lies outside the workspace
            (a garment whose remaining placements are all reachable is not dragged).
        recentre_counts_hidden: with ``recentre_blocked_only``, an uncertain (hidden) relevant landmark whose
            aligned target lies outside the workspace blocks too: once stretching has uncovered it, it must be
            placed there.
        sticky_alignment: with ``robust_alignment``, when two landmark sets fit the template equally well (as many
            landmarks agree), keep the set the last step aligned to, so the targets do not flip between two
            readings from one step to the next (a skirt folded at the waist: its waist pair or its hem pair).
        pair_hold_nearest: in a pair placement where every other certain landmark is already in place, the second
            hand holds the one nearest the landmark being placed (the cloth the pull would drag: a sleeve's pull
            drags its shoulder's collar) instead of the one with the largest error.
        settle_within_tolerance: with ``skip_failed_placements``, stop with success when every relevant landmark is
            certain, the ones still beyond ``place_tolerance_m`` are all skipped (their last placement did not move
            them), and under the plain least-squares fit of the template (the fit success is judged by) every one
            lies within ``tolerance_m`` by at least its own standard deviation (``sqrt(U_i)``): a garment within
            tolerance whose last few millimetres no placement fixes is not stretched or dragged apart again.
        directed_min_share: a directed stretch that the workspace's edge cuts to less than this share of ``pull_m``
            gives way to a random one (the garment's far side already at the edge: a 1 cm pull changes nothing);
            0 keeps any pull of at least ``min_pull_m``.
    """

    camera: str = "top"
    view_size_px: int = 400
    view_px_per_m: float = 340.0
    plane_z_m: float = 0.0021
    segment_threshold: float = 60.0
    min_area_m2: float = 0.01
    landmark_weights: tuple[float, ...] = (1.0,) * NUM_LANDMARKS
    landmark_limit_m2: float = 4e-4
    network_rotations_deg: tuple[float, ...] = ()
    class_limit: float = 0.5
    off_cloth_m: float = 0.0
    tolerance_m: float = 0.03
    place_tolerance_m: float = 0.02
    pull_m: float = 0.15
    min_pull_m: float = 0.01
    max_pull_m: float = 0.35
    lift_m: float = 0.08
    lift_per_m: float = 0.5
    stretch_lift_m: float = 0.02
    place_motion: str = "box"
    edge_margin_m: float = 0.03
    grasp_inset_m: float = 0.01
    max_steps: int = 20
    stall_steps: int = 6
    progress_m: float = 0.005
    ordering: str = "paper"
    stretch: str = "random"
    robust_alignment: bool = False
    skip_failed_placements: bool = False
    recentre: bool = False
    placement_gain: float = 0.3
    pair_placement: bool = False
    pair_min_distance_m: float = 0.08
    pair_anchor_deg: float = 0.0
    recentre_blocked_only: bool = False
    recentre_counts_hidden: bool = False
    sticky_alignment: bool = False
    pair_hold_nearest: bool = False
    settle_within_tolerance: bool = False
    directed_min_share: float = 0.0

    def __post_init__(self) -> None:
        if self.ordering not in ORDERINGS:
            raise ValueError(f"ordering must be one of {ORDERINGS}, got {self.ordering!r}")
        if self.place_motion not in PLACE_MOTIONS:
            raise ValueError(f"place_motion must be one of {PLACE_MOTIONS}, got {self.place_motion!r}")
        if self.stretch not in STRETCHES:
            raise ValueError(f"stretch must be one of {STRETCHES}, got {self.stretch!r}")
        if not self.off_cloth_m >= 0.0:
            raise ValueError(f"off_cloth_m must be >= 0, got {self.off_cloth_m}")
        if any(not -90.0 < float(a) < 90.0 or float(a) == 0.0 for a in self.network_rotations_deg):
            raise ValueError(f"network_rotations_deg must be non-zero angles within (-90, 90), got "
                             f"{self.network_rotations_deg}")  # fmt: skip
        if len(self.landmark_weights) != NUM_LANDMARKS:
            raise ValueError(f"landmark_weights needs {NUM_LANDMARKS} values, got {len(self.landmark_weights)}")
        if not 0 < self.min_pull_m <= self.pull_m <= self.max_pull_m:
            raise ValueError("need 0 < min_pull_m <= pull_m <= max_pull_m")
        if not 0 < self.place_tolerance_m <= self.tolerance_m:
            raise ValueError("need 0 < place_tolerance_m <= tolerance_m")
        if not 0.0 <= self.directed_min_share <= 1.0:
            raise ValueError(f"directed_min_share must be in [0, 1], got {self.directed_min_share}")
        if not 0.0 <= self.pair_anchor_deg < 180.0:
            raise ValueError(f"pair_anchor_deg must be in [0, 180), got {self.pair_anchor_deg}")


@dataclass(frozen=True)
class OracleConfig:
    """Oracle perception: the simulator's true landmarks with configurable errors.

    Attributes:
        noise_m: standard deviation of the Gaussian noise added to each visible landmark (table metres).
        dropout: probability that a visible landmark is reported as uncertain.
        category_error: probability that an observation reports a wrong category (another template's).
        visible_sigma_m: the standard deviation the oracle reports for a visible landmark (its covariance).
        hidden_sigma_m: the standard deviation it reports (and the noise it adds) for a hidden or dropped one.
        category_prob: the probability it reports for the category it names.
    """

    noise_m: float = 0.0
    dropout: float = 0.0
    category_error: float = 0.0
    visible_sigma_m: float = 0.005
    hidden_sigma_m: float = 0.08
    category_prob: float = 0.95


def _build(cls: type, values: Mapping[str, Any], where: str) -> Any:
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}; known: {sorted(names)}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    return cls(**kwargs)


def default_config_path() -> Path:
    """The shipped ``stretching.yaml``."""
    return Path(str(resources.files("cml.configs").joinpath("manipulation", "stretching.yaml")))


def load_config(
    path: str | Path | None = None, policy: Mapping[str, Any] | None = None, oracle: Mapping[str, Any] | None = None
) -> tuple[StretchConfig, OracleConfig]:
    """Read ``{policy: {...}, oracle: {...}}`` from ``path`` (default: the shipped file), then apply overrides.

    Raises:
        ValueError: for an unknown key or an invalid value.
    """
    p = Path(path) if path is not None else default_config_path()
    raw = yaml.safe_load(p.read_text()) or {}
    if not isinstance(raw, dict):
        raise ValueError(f"{p}: expected a mapping with 'policy' and 'oracle'")
    pol = _build(StretchConfig, {**(raw.get("policy") or {}), **(policy or {})}, f"{p}: policy")
    ora = _build(OracleConfig, {**(raw.get("oracle") or {}), **(oracle or {})}, f"{p}: oracle")
    return pol, ora


def with_overrides(config: StretchConfig, **changes: Any) -> StretchConfig:
    """A copy of ``config`` with ``changes`` (validated)."""
    return replace(config, **changes)
