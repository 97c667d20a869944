"""Dressing trials in the simulator: labelled image streams (open loop) and closed-loop dressing with failure
detection and recovery.

A trial (:class:`Trial`) draws a body and a seated pose (:func:`~cml.robot.sim.mannequin.sample_spec`,
:func:`~cml.robot.sim.mannequin.sample_pose`), a trouser material, and the robot's errors: a systematic offset of
every waypoint (calibration; most trials small, some large enough that a foot catches the rim or enters the wrong
tube) and a fresh execution error per attempt of a segment. Whether the dressing succeeds is decided by the physics;
the labels come from the simulator's ground truth (:mod:`cml.robot.sim.dressing_scene`).

The robot first looks at the legs (a depth image before the trousers are brought in), fits them
(:func:`~cml.classic.trousers.legs.fit_legs`) and plans (:func:`~cml.classic.trousers.trajectory.plan_trajectory`).

- :func:`record_stream`: the four segments without watching (the database's and the evaluation's streams; also the
  closed loop "without recovery").
- :func:`run_closed_loop`: the same trial while the state estimator watches every frame; a failure state (or a wrist
  force above the threshold) stops the segment, the rims retract along the path they came and the segment is
  repeated (at most ``max_retries`` times), then the dressing continues. Until the first stop it is the same run
  as :func:`record_stream` (same seeds, deterministic physics).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from cml.classic.trousers.config import TrousersConfig
from cml.classic.trousers.estimator import FeatureDatabase, StateEstimate, StateEstimator
from cml.classic.trousers.flow import SkinModel, UnknownState
from cml.classic.trousers.legs import LegModel, fit_legs, project_legs
from cml.classic.trousers.trajectory import Plan, Segment, plan_trajectory
from cml.robot.sim.dressing_scene import DressingScene, Frame, SceneConfig, quat_for_normal, smooth_states
from cml.robot.sim.dressing_states import FAILURE_STATES
from cml.robot.sim.mannequin import MannequinPose, MannequinSpec, sample_pose, sample_spec

#: Depth image size of the leg fitting.
DEPTH_SIZE = (320, 240)


@dataclass(frozen=True)
class Trial:
    """One dressing trial's draw.

    Attributes:
        seed: the draw's seed.
        material: trouser material preset.
        spec: the body.
        pose: the seated pose.
        offset_m: (3,) the systematic waypoint error.
        noise_m: standard deviation of the per-attempt execution error (x, y; a third of it in z).
    """

    seed: int
    material: str
    spec: MannequinSpec
    pose: MannequinPose
    offset_m: tuple[float, float, float]
    noise_m: float = 0.015


def sample_trial(seed: int, material: str, large_error_share: float = 0.5) -> Trial:
    """A trial: body and pose around the defaults; with probability ``large_error_share`` a lateral calibration
    error of 4-15 cm (either side), otherwise under 3 cm; up to 3 cm front/back."""
    rng = np.random.default_rng([seed, 7])
    spec, pose = sample_spec(rng), sample_pose(rng)
    if rng.uniform() < large_error_share:
        dx = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.04, 0.15))
    else:
        dx = float(rng.uniform(-0.03, 0.03))
    dy = float(rng.uniform(-0.03, 0.03))
    return Trial(seed, material, spec, pose, (dx, dy, 0.0))


@dataclass
class Prepared:
    """A trial's scene with the legs fitted and the plan made (``legs`` None when no legs were found)."""

    scene: DressingScene
    legs: dict[str, LegModel] | None
    plan: Plan | None
    leg_mask: np.ndarray
    skin: SkinModel | None
    depth: np.ndarray
    fit_error: str = ""


def prepare(trial: Trial, config: TrousersConfig | None = None, scene_config: SceneConfig | None = None) -> Prepared:
    """Build the scene, look at the legs (before the trousers come: they are not drawn), fit them, plan."""
    cfg = config or TrousersConfig()
    scene = DressingScene(trial.spec, trial.pose, trial.material, scene_config)
    w, h = scene.config.width_px, scene.config.height_px
    _, _, depth = scene.render(*DEPTH_SIZE, depth=True, hide_trousers=True)
    assert depth is not None
    try:
        legs = fit_legs(depth, scene.intrinsics(*DEPTH_SIZE), scene.extrinsics(), cfg.legs)
    except UnknownState as e:
        return Prepared(scene, None, None, np.zeros((h, w), bool), None, depth, str(e))
    tr = scene.config.trousers
    plan = plan_trajectory(legs, tr.leg.radius_top_m, tr.rim_gap_m, cfg.trajectory)
    leg_mask = project_legs(legs, scene.intrinsics(), scene.extrinsics(), w, h)
    rgb0, _, _ = scene.render(hide_trousers=True)
    skin = SkinModel(rgb0, leg_mask)
    return Prepared(scene, legs, plan, leg_mask, skin, depth)


def _attempt_offset(trial: Trial, segment: int, attempt: int) -> np.ndarray:
    rng = np.random.default_rng([trial.seed, 11, segment, attempt])
    return np.asarray(trial.offset_m) + rng.normal(0.0, trial.noise_m, 3) * np.array([1.0, 1.0, 0.3])


def _segment_targets(seg: Segment, offset: np.ndarray) -> list[dict[str, tuple[np.ndarray, np.ndarray]]]:
    return [{s: (w.centre + offset, quat_for_normal(w.normal)) for s, w in step.items()} for step in seg.steps]


@dataclass
class StreamResult:
    """A recorded stream.

    Attributes:
        trial: the draw.
        frames: the frames (images, masks, per-frame ground truth).
        states: (N,) the smoothed ground-truth state per frame.
        success: the dressing ended in phase 4 with each leg in its own tube.
        wall_s: ``{"physics", "render", "fit", "total"}`` seconds.
        fit_error: why the legs could not be fitted ("" when they were).
        legs: the fitted legs.
        leg_mask: the projected leg model at the stream's size.
        skin: the skin colour model.
    """

    trial: Trial
    frames: list[Frame]
    states: np.ndarray
    success: bool
    wall_s: dict[str, float]
    fit_error: str = ""
    legs: dict[str, LegModel] | None = None
    leg_mask: np.ndarray | None = None
    skin: SkinModel | None = None


def record_stream(trial: Trial, config: TrousersConfig | None = None,
                  scene_config: SceneConfig | None = None) -> StreamResult:
    """Run the trial open loop (all four segments, first attempts only) and record every frame."""
    cfg = config or TrousersConfig()
    t0 = time.perf_counter()
    prep = prepare(trial, cfg, scene_config)
    t_fit = time.perf_counter() - t0
    sc = prep.scene
    try:
        if prep.plan is None:
            return StreamResult(trial, [], np.zeros(0, np.int64), False,
                                {"physics": 0.0, "render": sc.render_s, "fit": t_fit,
                                 "total": time.perf_counter() - t0}, prep.fit_error)
        sc.render_s = 0.0
        sc.recording = True
        for k, seg in enumerate(prep.plan.segments):
            for targets in _segment_targets(seg, _attempt_offset(trial, k, 0)):
                sc.move(targets, cfg.trajectory.speed_mps)
        sc.step(int(round(0.5 / sc.config.timestep_s)))
        states = smooth_states([f.truth.state for f in sc.frames])
        return StreamResult(trial, sc.frames, states, bool(states[-1] == 4),
                            {"physics": sc.physics_s, "render": sc.render_s, "fit": t_fit,
                             "total": time.perf_counter() - t0}, "", prep.legs, prep.leg_mask, prep.skin)
    finally:
        sc.close()


@dataclass
class ClosedLoopResult:
    """A closed-loop trial.

    Attributes:
        trial: the draw.
        success: the dressing ended in phase 4 with each leg in its own tube.
        recoveries: segment repeats made.
        triggers: what stopped each repeated attempt (``vision <state>`` or ``force <N>``).
        estimates: the estimate after every frame.
        states: (N,) smoothed ground truth per frame.
        wall_s: seconds spent (``physics``, ``render``, ``estimate``, ``total``).
        fit_error: why the legs could not be fitted.
    """

    trial: Trial
    success: bool
    recoveries: int
    triggers: list[str] = field(default_factory=list)
    estimates: list[StateEstimate] = field(default_factory=list)
    states: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    wall_s: dict[str, float] = field(default_factory=dict)
    fit_error: str = ""


def run_closed_loop(trial: Trial, db: FeatureDatabase, config: TrousersConfig | None = None,
                    scene_config: SceneConfig | None = None) -> ClosedLoopResult:
    """Dress with the state estimator watching and recovery as ``config.recovery`` says."""
    cfg = config or TrousersConfig()
    rec = cfg.recovery
    t0 = time.perf_counter()
    prep = prepare(trial, cfg, scene_config)
    sc = prep.scene
    try:
        if prep.plan is None or prep.skin is None:
            return ClosedLoopResult(trial, False, 0, fit_error=prep.fit_error)
        est = StateEstimator(db, prep.leg_mask, prep.skin, cfg)
        estimates: list[StateEstimate] = []
        triggers: list[str] = []
        t_est = [0.0]
        state: dict[str, object] = {"stop": "", "retries_left": 0}

        def watch() -> bool:
            t = time.perf_counter()
            e = est.update(sc.frames[-1].rgb)
            t_est[0] += time.perf_counter() - t
            estimates.append(e)
            if not rec.enabled or int(state["retries_left"]) <= 0:  # type: ignore[call-overload]
                return False
            if rec.use_vision and e.carried in FAILURE_STATES:
                state["stop"] = f"vision {e.carried}"
                return True
            force = float(np.max(np.linalg.norm(sc.frames[-1].truth.force_n, axis=1)))
            if force > rec.force_threshold_n:
                state["stop"] = f"force {force:.0f}"
                return True
            return False

        sc.recording = True
        sc.render_s = 0.0
        recoveries = 0
        for k, seg in enumerate(prep.plan.segments):
            attempt = 0
            state["retries_left"] = rec.max_retries if rec.enabled else 0
            while True:
                start = {s: sc.gripper_pose(s) for s in ("left", "right")}
                visited = [start]
                done = True
                for targets in _segment_targets(seg, _attempt_offset(trial, k, attempt)):
                    arrived = sc.move(targets, cfg.trajectory.speed_mps, watch=watch)
                    visited.append({s: sc.gripper_pose(s) for s in ("left", "right")})
                    if not arrived:
                        done = False
                        break
                if done:
                    break
                triggers.append(str(state["stop"]))
                state["retries_left"] = int(state["retries_left"]) - 1  # type: ignore[call-overload]
                recoveries += 1
                attempt += 1
                for back in reversed(visited[:-1]):  # retract along the path the rims came
                    sc.move(dict(back), cfg.trajectory.speed_mps)
                est.reset(seg.phase)
        sc.step(int(round(0.5 / sc.config.timestep_s)))
        states = smooth_states([f.truth.state for f in sc.frames])
        return ClosedLoopResult(trial, bool(states[-1] == 4), recoveries, triggers, estimates, states,
                                {"physics": sc.physics_s, "render": sc.render_s, "estimate": t_est[0],
                                 "total": time.perf_counter() - t0})
    finally:
        sc.close()
