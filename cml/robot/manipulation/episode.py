"""The closed loop on any :class:`cml.robot.interface.Robot`: analyse, decide, check, act, until a stop rule.

Per step the log holds the view image (PNG), the landmarks with their uncertainties, the mode, the action and the
template error (believed, and true where the robot's observations carry ground truth, as the simulator's do); an
episode ends with a GIF of its views. Success is judged from the TRUE landmarks (:func:`true_errors`), never from
the policy's belief; the policy's own stop on success is recorded beside it, so a false success is visible.

A command is sent only after the policy's limits (:func:`~cml.robot.manipulation.policy.check_command`) and the
robot's motion check (:meth:`cml.robot.interface.Workspace.check_pick_place`) pass; a refusal ends the episode with
its reason, and the robot's own check stays in front of its motors (it refuses before anything moves).
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from cml.data.tables import NUM_LANDMARKS
from cml.robot.interface import Observation, Robot, WorkspaceError
from cml.robot.manipulation.analysis import Analysis, Perception, analyse
from cml.robot.manipulation.config import StretchConfig
from cml.robot.manipulation.oracle import category_name
from cml.robot.manipulation.policy import CommandRefused, Decision, check_command, decide, placement_lift
from cml.robot.manipulation.templates import Template, template_errors

OUTCOMES: tuple[str, ...] = ("success", "stalled", "step_limit", "refused", "lost")


@dataclass
class StepLog:
    """One step of an episode (lists so that it writes as JSON)."""

    step: int
    mode: str
    reason: str
    category: str
    category_prob: float
    landmarks_xy_m: list[list[float | None]]
    uncertainty_m2: list[float | None]
    certain: list[bool]
    landmark: int
    pick_xyz: list[float] | None
    place_xyz: list[float] | None
    belief_errors_m: list[float | None]
    belief_score_m: float | None
    true_errors_m: list[float | None] | None
    true_mean_m: float | None
    analysis_s: float
    policy_s: float
    robot_s: float
    image: str | None = None
    partner: int = -1
    partner_pick_xyz: list[float] | None = None
    partner_place_xyz: list[float] | None = None
    true_landmarks_xy_m: list[list[float | None]] | None = None


@dataclass
class EpisodeResult:
    """How an episode ended.

    Attributes:
        outcome: one of :data:`OUTCOMES` (``success`` = the policy stopped believing in success).
        reason: why it ended, in words.
        steps: commands executed.
        true_success: every relevant TRUE landmark within ``tolerance_m`` of the aligned template at the end.
        false_success: the policy stopped with success while the true landmarks were out of tolerance.
        initial_true_m: mean true landmark-to-template distance at the start.
        final_true_m: the same at the end.
        closeness_m: its minimum over the run.
        left_workspace: some observed garment point lay outside the workspace box at some step.
        bad_move: the garment left the workspace, or ended farther from the template than it started.
        category_correct: share of steps whose perceived category was the true one.
        refused_moved: a refused command changed the robot's state (its ``sim_time_s``, where it has one); must
            never be true.
        placed: landmarks carried by executed placements (a pair placement carries two).
        placed_in_place: of those, how many were truly within ``tolerance_m`` of the template already: the
            perception called them misplaced.
        placed_misread: of those, how many the perception saw more than ``tolerance_m`` from where they truly
            were: the gripper went for the wrong spot.
        log: the steps.
        frames: (h, w, 3) uint8 annotated views, when kept.
    """

    outcome: str
    reason: str
    steps: int
    true_success: bool
    false_success: bool
    initial_true_m: float
    final_true_m: float
    closeness_m: float
    left_workspace: bool
    bad_move: bool
    category_correct: float
    refused_moved: bool = False
    placed: int = 0
    placed_in_place: int = 0
    placed_misread: int = 0
    log: list[StepLog] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)

    def summary(self) -> dict[str, object]:
        d = asdict(self)
        d.pop("log")
        d.pop("frames")
        return d


def _list(a: np.ndarray) -> list:
    return [None if not np.isfinite(x) else float(x) for x in np.asarray(a, np.float64).ravel()]


def true_errors(observation: Observation, templates: Mapping[str, Template]) -> np.ndarray | None:
    """(8,) true distances of the landmarks from their category's template, aligned to all of them (NaN for
    landmarks the category lacks), or ``None`` without ground truth or template."""
    if observation.landmarks_xyz is None:
        return None
    template = templates.get(category_name(int(observation.meta.get("category", -1))))  # type: ignore[call-overload]
    if template is None:
        return None
    return template_errors(template, observation.landmarks_xyz[:, :2])


def _placement_checks(carried: list[int], believed_xy_m: np.ndarray, observation: Observation,
                      true_errors_m: np.ndarray | None, tolerance_m: float) -> tuple[int, int]:
    """Of the landmarks a placement carries: how many were truly within ``tolerance_m`` of the template already,
    and how many were seen more than ``tolerance_m`` from their true table-plane position (0, 0 without truth)."""
    in_place = misread = 0
    for k in carried:
        if true_errors_m is not None and np.isfinite(true_errors_m[k]) and true_errors_m[k] <= tolerance_m:
            in_place += 1
        if observation.landmarks_xyz is not None and np.all(np.isfinite(observation.landmarks_xyz[k, :2])):
            off = float(np.linalg.norm(np.asarray(believed_xy_m[k], np.float64) - observation.landmarks_xyz[k, :2]))
            misread += int(off > tolerance_m)
    return in_place, misread


def draw_step(analysis: Analysis, decision: Decision, step: int) -> np.ndarray:
    """The view with the contour (white), landmarks (green certain, red uncertain), aligned template targets (blue
    crosses) and the action (yellow arrow; the second hand of a pair placement orange)."""
    img = np.ascontiguousarray(analysis.view_rgb.copy())
    view = analysis.view
    if len(analysis.contour_px):
        cv2.polylines(img, [analysis.contour_px.astype(np.int32).reshape(-1, 1, 2)], True, (255, 255, 255), 1)
    for k in range(NUM_LANDMARKS):
        t = decision.aligned_m[k]
        if np.all(np.isfinite(t)):
            u, v = view.to_view_px(t[None])[0]
            cv2.drawMarker(img, (int(round(u)), int(round(v))), (60, 120, 255), cv2.MARKER_CROSS, 10, 2)
        p = analysis.landmarks_px[k]
        if np.all(np.isfinite(p)) and analysis.uncertainty_m2[k] < 1.0:
            colour = (40, 220, 40) if analysis.certain[k] else (230, 40, 40)
            cv2.circle(img, (int(round(p[0])), int(round(p[1]))), 4, colour, -1)
    arrows = [(decision.pick_xyz, decision.place_xyz, (255, 230, 0)),
              (decision.partner_pick_xyz, decision.partner_place_xyz, (255, 140, 0))]  # fmt: skip
    for start, end, colour in arrows:
        if start is not None and end is not None:
            a, b = view.to_view_px(np.stack([start, end]))
            cv2.arrowedLine(img, tuple(int(x) for x in a.round()), tuple(int(x) for x in b.round()), colour, 2,
                            tipLength=0.2)  # fmt: skip
    cv2.putText(img, f"{step}: {decision.mode}", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1)
    return img


def write_gif(frames: list[np.ndarray], path: Path, seconds_per_frame: float = 0.6) -> Path:
    """Frames ``(h, w, 3) uint8`` -> an animated GIF (Pillow)."""
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 * seconds_per_frame), loop=0)
    return path


def run_episode(
    robot: Robot,
    perception: Perception,
    templates: Mapping[str, Template],
    config: StretchConfig,
    rng: np.random.Generator,
    out_dir: str | Path | None = None,
    keep_frames: bool = False,
) -> EpisodeResult:
    """Run the stretching loop from the robot's current state until a stop rule.

    Args:
        robot: a simulator or a real robot (:class:`~cml.robot.interface.Robot`).
        perception: oracle or network.
        templates: category name -> template.
        config: the policy's settings.
        rng: the policy's random stream (stochastic stretching).
        out_dir: when given, write ``step_XXX.png``, ``log.jsonl``, ``episode.json`` and ``episode.gif`` there.
        keep_frames: keep the annotated views in :attr:`EpisodeResult.frames` (always when ``out_dir`` is given).

    Raises:
        TypeError: ``pair_placement`` with a robot that has no ``pick_place_pair``, before anything moves.
    """
    if config.pair_placement and not callable(getattr(robot, "pick_place_pair", None)):
        raise TypeError(
            f"pair_placement needs a robot with both hands (Robot.pick_place_pair); {type(robot).__name__} has none: "
            "set pair_placement: false for a one-armed robot"
        )
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    log: list[StepLog] = []
    frames: list[np.ndarray] = []
    true_means: list[float] = []
    cat_ok: list[bool] = []
    best, since_best, steps = np.inf, 0, 0
    left_ws = False
    outcome, reason = "step_limit", f"step limit {config.max_steps}"
    ws = robot.workspace
    speed = float(getattr(robot, "speed_mps", ws.max_speed_mps))
    final_true: np.ndarray | None = None
    refused_moved = False
    placed = placed_in_place = placed_misread = 0
    skip: set[int] = set()
    last_place: tuple[int, float] | None = None  # the landmark placed last and its error before
    fitted: np.ndarray | None = None  # the landmarks the last step's template was aligned to
    bounds = (np.asarray(ws.min_xyz_m[:2], np.float64), np.asarray(ws.max_xyz_m[:2], np.float64))
    for step in range(config.max_steps + 1):
        obs = robot.observe(config.camera)
        t0 = time.perf_counter()
        analysis = analyse(obs, perception, config)
        t1 = time.perf_counter()
        decision = decide(analysis, templates, config, rng, bounds, frozenset(skip), ws.max_lift_m, fitted)
        if last_place is not None and config.skip_failed_placements and decision.mode == "place":
            k, error_before = last_place
            if decision.landmark == k and not decision.errors_m[k] <= (1 - config.placement_gain) * error_before:
                skip.add(k)  # the last placement of this landmark did not bring it closer: do something else
                decision = decide(analysis, templates, config, rng, bounds, frozenset(skip), ws.max_lift_m, fitted)
        fitted = decision.fitted
        last_place = None
        t2 = time.perf_counter()
        te = true_errors(obs, templates)
        final_true = te
        if te is not None:
            true_means.append(float(np.nanmean(te)))
        cat_ok.append(analysis.category == category_name(int(obs.meta.get("category", -1))))  # type: ignore[call-overload]
        contour = analysis.contour_xy_m()
        lo, hi = np.asarray(ws.min_xyz_m[:2]), np.asarray(ws.max_xyz_m[:2])
        if len(contour) and (np.any(contour < lo) or np.any(contour > hi)):
            left_ws = True
        entry = StepLog(
            step=step, mode=decision.mode, reason=decision.reason, category=analysis.category,
            category_prob=analysis.category_prob, landmarks_xy_m=[_list(r) for r in analysis.landmarks_xy_m],
            uncertainty_m2=_list(analysis.uncertainty_m2), certain=[bool(c) for c in analysis.certain],
            landmark=decision.landmark, pick_xyz=None if decision.pick_xyz is None else _list(decision.pick_xyz),  # type: ignore[arg-type]
            place_xyz=None if decision.place_xyz is None else _list(decision.place_xyz),  # type: ignore[arg-type]
            belief_errors_m=_list(decision.errors_m),
            belief_score_m=None if not np.isfinite(decision.score_m) else float(decision.score_m),
            true_errors_m=None if te is None else _list(te), true_mean_m=true_means[-1] if te is not None else None,
            analysis_s=t1 - t0, policy_s=t2 - t1, robot_s=0.0, partner=decision.partner,
            partner_pick_xyz=None if decision.partner_pick_xyz is None else _list(decision.partner_pick_xyz),  # type: ignore[arg-type]
            partner_place_xyz=None if decision.partner_place_xyz is None else _list(decision.partner_place_xyz),  # type: ignore[arg-type]
            true_landmarks_xy_m=None if obs.landmarks_xyz is None else [_list(r) for r in obs.landmarks_xyz[:, :2]],
        )  # fmt: skip
        log.append(entry)
        if out is not None or keep_frames:
            frame = draw_step(analysis, decision, step)
            frames.append(frame)
            if out is not None:
                name = f"step_{step:03d}.png"
                cv2.imwrite(str(out / name), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
                entry.image = name
        if decision.mode in ("success", "lost"):
            outcome, reason = decision.mode, decision.reason
            break
        if decision.mode == "stuck":
            outcome, reason = "stalled", decision.reason
            break
        if step == config.max_steps:
            break
        score = decision.score_m if np.isfinite(decision.score_m) else config.pull_m
        if score < best - config.progress_m:
            best, since_best = score, 0
        else:
            since_best += 1
            if since_best >= config.stall_steps:
                outcome, reason = "stalled", f"no progress for {config.stall_steps} steps"
                break
        try:
            pick, place = check_command(decision, config)
            lift = config.stretch_lift_m
            if decision.mode == "place":
                lift = placement_lift(float(np.linalg.norm(place[:2] - pick[:2])), config, ws.max_lift_m)
            ws.check_pick_place(pick, place, lift, speed)
            if decision.partner >= 0:
                ws.check_pick_place(decision.partner_pick_xyz, decision.partner_place_xyz, decision.partner_lift_m,
                                    speed)  # fmt: skip
        except (CommandRefused, WorkspaceError) as e:
            outcome, reason = "refused", f"refused before sending: {e}"
            break
        t3 = time.perf_counter()
        clock = getattr(robot, "sim_time_s", None)
        try:
            arc = decision.mode == "place" and config.place_motion == "arc"
            if decision.partner >= 0:
                robot.pick_place_pair(np.stack([pick, np.asarray(decision.partner_pick_xyz)]),
                                      np.stack([place, np.asarray(decision.partner_place_xyz)]),
                                      (lift, decision.partner_lift_m), arc=arc)  # fmt: skip
            elif arc:
                robot.pick_place(pick, place, lift, arc=True)
            else:
                robot.pick_place(pick, place, lift)
        except WorkspaceError as e:  # the robot's own check (e.g. no cloth under the pick): nothing moved
            outcome, reason = "refused", f"refused by the robot: {e}"
            refused_moved = clock is not None and getattr(robot, "sim_time_s", None) != clock
            break
        entry.robot_s = time.perf_counter() - t3
        steps += 1
        if decision.mode == "place":
            last_place = (decision.landmark, float(decision.errors_m[decision.landmark]))
            carried = [decision.landmark] + ([decision.partner] if decision.partner >= 0 else [])
            placed += len(carried)
            in_place, misread = _placement_checks(carried, analysis.landmarks_xy_m, obs, te, config.tolerance_m)
            placed_in_place += in_place
            placed_misread += misread
        else:
            skip.clear()
    if out is not None:
        with (out / "log.jsonl").open("w") as f:
            for row in log:
                f.write(json.dumps(asdict(row)) + "\n")
    tol = config.tolerance_m
    true_success = final_true is not None and bool(np.all(np.nan_to_num(final_true, nan=0.0) <= tol))
    initial = true_means[0] if true_means else np.nan
    final = true_means[-1] if true_means else np.nan
    result = EpisodeResult(
        outcome=outcome,
        reason=reason,
        steps=steps,
        true_success=true_success,
        false_success=outcome == "success" and not true_success,
        initial_true_m=initial,
        final_true_m=final,
        closeness_m=float(np.min(true_means)) if true_means else np.nan,
        left_workspace=left_ws,
        bad_move=left_ws or bool(final > initial),
        category_correct=float(np.mean(cat_ok)) if cat_ok else np.nan,
        refused_moved=refused_moved,
        placed=placed,
        placed_in_place=placed_in_place,
        placed_misread=placed_misread,
        log=log,
        frames=frames,
    )
    if out is not None:
        (out / "episode.json").write_text(json.dumps(result.summary(), indent=1))
        if frames:
            write_gif(frames, out / "episode.gif")
    return result
