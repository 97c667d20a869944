"""``cml-eval-arm-dressing``: the paper's Table I in simulation, detector ROC, re-planning and speech figures.

Every run starts from the simulator's ground-truth arm (:data:`~.scene.POSES`), seen through motion capture with
:data:`MOCAP_STD_M` of noise per axis on every joint; the plan is made from the noisy joints. Labels come from the
simulator only (:func:`~.sim.sleeve_state`).

**Table I** (closed loop, the paper's strategy): ten poses x two jackets x ``--repeats`` motion-capture draws,
without and with voice corrections. The robot executes the plan with the gyroscope detector live (band from
:data:`BAND_REPEATS` garment-free repeats of the same plan, ``k = 3``); an alarm stops the motion, the robot backs off
0.05 m and tries the offsets (up, towards the thumb, both) until an attempt arrives or the offsets run out. An alarm
or a speed-law halt within :data:`FINAL_ZONE_M` of the path's end is arrival (the armhole is at the shoulder, where
it meets the torso). With HRI, before the motion the simulated user looks at how far the sleeve opening's centre is off
the line of their true hand (the part across the hand; along it does not matter), in their own frame, and says
the word of the largest component while it exceeds half a step
(:data:`USER_TOLERANCE_M`, at most :data:`MAX_WORDS` words, then "yes"); each word is spoken by espeak-ng, heard
through :func:`~.speech.microphone` noise and recognized by pocketsphinx, and the *recognized* word (or nothing, on
a refusal) is what the robot acts on: a motion word is asked back ("up?", :func:`~.hri.ask`), the user answers
"yes" when the question is the word they said and "no" otherwise (spoken and recognized the same way), and the
robot moves only on a recognized "yes" (:func:`~.hri.confirmed_correction`). Dressing time is simulated motion
time plus the spoken words', questions' and answers' durations and the 0.03 m correction moves at
:data:`CORRECTION_SPEED_MPS`.

**Arm moved**: the user bends the elbow 20 degrees once the opening has passed the wrist; the robot either carries
on with its plan or stops when motion capture shows the new arm and re-plans from where the opening is.

**Detection ROC** (open loop: the motion never stops, so one run scores every threshold): nominal runs, runs with
an injected snag (a constant :data:`INJECT_FORCE_N` pull on the cuff against the motion from a random moment) and
the nominal runs that failed by the ground truth (physical failures: the hand missed the cuff). For each sensor and
band width ``k``: false alarms per nominal successful run (a run with an alarm before the final zone), detection
of injected snags (an alarm after the injection) and its delay, and alarms on physical failures.

Usage::

    cml-eval-arm-dressing --out outputs/arm_dressing                 # the reported counts
    cml-eval-arm-dressing --out outputs/arm_dressing --repeats 5 --roc-repeats 3   # more draws
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cml.classic.arm_dressing.detectors import BandDetector, ConfidenceBand, first_alarm
from cml.classic.arm_dressing.hri import MOTION_WORDS, STEP_M, UserFrame, ask, confirmed_correction
from cml.classic.arm_dressing.planner import Plan, PlanError, PlannerConfig, plan_dressing
from cml.classic.arm_dressing.replan import (
    SNAG_OFFSETS,
    replan_after_snag,
    replan_arm_moved,
    snag_offsets,
    thumb_direction,
)
from cml.classic.arm_dressing.scene import JACKETS, POSES, ArmPose, SceneConfig, arm_truth, build_scene
from cml.classic.arm_dressing.sensors import SENSOR_NOISE, SENSORS, noisy_joints
from cml.classic.arm_dressing.sim import STOPPED_BY_SPEED_LAW, ExecConfig, Trace, Tracking, execute, sleeve_state
from cml.classic.report import (
    Column,
    interval_table,
    json_safe,
    median_with_interval,
    rate_with_interval,
    replace_block,
)
from cml.errors import UserError, run_cli
from cml.markdown import markdown_table
from cml.robot.interface import WorkspaceError

MOCAP_STD_M = 0.025
BAND_REPEATS = 20
SPEED_JITTER = 0.005
DETECTOR_SENSOR = "gyro"
DETECTOR_K = 3.0
DETECTOR_WINDOW = 5
FINAL_ZONE_M = 0.10
USER_TOLERANCE_M = 0.5 * STEP_M
MAX_WORDS = 6
CORRECTION_SPEED_MPS = 0.05
MIC_SNR_DB = 40.0
INJECT_FORCE_N = 12.0
TRACKING = Tracking()
#: Control steps of tracking variation drawn per run (60 s at 100 Hz; longer runs hold the last value).
TRACKING_STEPS = 6000
K_GRID: tuple[float, ...] = (2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 15.0, 20.0, 30.0)
USER = UserFrame.facing(-math.pi / 2)  # the mannequin faces -y


def planner_config(scene: SceneConfig) -> PlannerConfig:
    """The planner for the scene's sleeve: the gripper on top of an opening of the sleeve's armhole."""
    r = scene.sleeve.radius_top_m
    return PlannerConfig(rim_offset_m=r, sleeve_opening_m=2 * r)


@dataclass
class Setup:
    """What every run shares."""

    scene: SceneConfig
    planner: PlannerConfig
    execution: ExecConfig


def default_setup() -> Setup:
    scene = SceneConfig()
    return Setup(scene, planner_config(scene), ExecConfig())


# ------------------------------------------------------------------------------------------------ bands
def nominal_bands(setup: Setup, pose: ArmPose, plan: Plan, joints_est: dict[str, np.ndarray], q_ref: np.ndarray,
                  rng: np.random.Generator, repeats: int = BAND_REPEATS) -> dict[str, ConfidenceBand]:  # fmt: skip
    """The paper's bands: ``repeats`` garment-free runs of ``plan`` (controller speed jitter, fresh sensor noise)."""
    free = build_scene(pose, None, plan.axis_m[0], -plan.tangents[0], setup.scene)
    runs: dict[str, list[np.ndarray]] = {s: [] for s in SENSORS}
    for _ in range(repeats):
        tr = execute(free, plan, joints_est, q_ref, setup.execution, speed_scale=1.0 + rng.normal(0.0, SPEED_JITTER),
                     tracking=_tracking(setup, rng))
        for s in SENSORS:
            runs[s].append(SENSOR_NOISE[s].apply(tr.signal(s), 1.0 / setup.execution.control_dt_s, rng))
    return {s: ConfidenceBand.fit(runs[s], window=DETECTOR_WINDOW) for s in SENSORS}


def _tracking(setup: Setup, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return TRACKING.sample(TRACKING_STEPS, setup.execution.control_dt_s, rng)


def _in_final_zone(plan: Plan, s_m: float) -> bool:
    return s_m >= plan.length_m - FINAL_ZONE_M


# ---------------------------------------------------------------------------------------------- Table I
class Speech:
    """The voice and the recognizer, made once (raises :class:`~.speech.SpeechUnavailable` when the packages are
    missing)."""

    def __init__(self) -> None:
        from cml.classic.arm_dressing.speech import Recognizer, Voice

        self.voice = Voice()
        self.recognizer = Recognizer()


def user_corrections(setup: Setup, truth: dict[str, np.ndarray], est: dict[str, np.ndarray], speech: Speech,
                     rng: np.random.Generator) -> tuple[np.ndarray, float, list[dict[str, Any]]]:  # fmt: skip
    """The simulated user's voice corrections before the motion, each asked back by the robot.

    Returns:
        ``(correction (3,), seconds spent, one record per correction: said, heard, and when a motion word was
        heard the robot's question, the user's answer, what the robot heard of it and whether it moved; then the
        closing "yes")``.
    """
    from cml.classic.arm_dressing.speech import SAMPLE_RATE_HZ, Refusal, microphone

    wrist, tip = np.asarray(truth["wrist"]), np.asarray(truth["fingertip"])
    along = (tip - wrist) / np.linalg.norm(tip - wrist)
    corr = np.zeros(3)
    seconds = 0.0
    log: list[dict[str, Any]] = []

    def say(word: str) -> tuple[str | None, float]:
        """The user says ``word``: what the robot recognized (None: refused) and the utterance's seconds."""
        nonlocal seconds
        pcm = microphone(speech.voice.synthesize(word, int(rng.integers(140, 191))), MIC_SNR_DB, rng)
        seconds += len(pcm) / SAMPLE_RATE_HZ
        try:
            heard: str | None = speech.recognizer.recognize(pcm).word
        except Refusal:
            heard = None
        return heard, len(pcm) / SAMPLE_RATE_HZ

    for _ in range(MAX_WORDS):
        plan = plan_dressing(est, setup.planner, corr)
        # What the user sees: how far the opening's centre is off the line of their hand (along it does not matter).
        off = plan.axis_m[0] - wrist
        err = -(off - (off @ along) * along)
        comps = {"forward": float(err @ USER.forward), "left": float(err @ USER.left), "up": float(err @ USER.up)}
        axis = max(comps, key=lambda a: abs(comps[a]))
        if abs(comps[axis]) <= USER_TOLERANCE_M:
            break
        word = axis if comps[axis] > 0 else {"forward": "backward", "left": "right", "up": "down"}[axis]
        heard, _ = say(word)
        entry: dict[str, Any] = {"said": word, "heard": heard}
        if heard in MOTION_WORDS:
            # The robot asks back; the user answers "yes" only to their own word.
            question = ask(str(heard))
            seconds += len(speech.voice.say(question)) / SAMPLE_RATE_HZ
            answer = "yes" if heard == word else "no"
            answer_heard, waited_s = say(answer)
            step = confirmed_correction(str(heard), answer_heard, waited_s, USER)
            moved = bool(np.any(step != 0))
            entry.update(asked=question, answered=answer, answer_heard=answer_heard, moved=moved)
            if moved:
                corr = corr + step
                seconds += STEP_M / CORRECTION_SPEED_MPS
        log.append(entry)
    heard, _ = say("yes")
    log.append({"said": "yes", "heard": heard})
    return corr, seconds, log


def _heard(entry: dict[str, Any]) -> str:
    """One :func:`user_corrections` record in a line: the heard word, and the heard answer after a question."""
    heard = str(entry["heard"])
    return f"{heard}?{entry['answer_heard']}" if "asked" in entry else heard


def _live_monitor(live: BandDetector, noise: np.ndarray) -> Any:
    """The live detector on the noisy sensor: ``"alarm"`` for a sample outside the band."""

    def monitor(i: int, sample: Any) -> str | None:
        return "alarm" if live.update(sample[DETECTOR_SENSOR] + noise[min(i, len(noise) - 1)]) else None

    return monitor


def dress(setup: Setup, pose: ArmPose, jacket: str, seed: int, hri: bool, speech: Speech | None,
          replan: bool = True, k: float = DETECTOR_K) -> dict[str, Any]:  # fmt: skip
    """One closed-loop dressing (see the module docstring); a record of what happened."""
    rng = np.random.default_rng([seed, POSES.index(pose), JACKETS.index(jacket)])
    truth = arm_truth(pose, setup.scene.mannequin)
    est = noisy_joints(truth, MOCAP_STD_M, rng)
    rec: dict[str, Any] = {"pose": pose.name, "jacket": jacket, "seed": seed, "hri": hri, "refused": None,
                           "words": [], "attempts": 0, "alarms": 0, "replans": 0, "stops": []}  # fmt: skip
    hri_s = 0.0
    corr = np.zeros(3)
    try:
        if hri:
            if speech is None:
                raise UserError("HRI runs need the speech packages")
            corr, hri_s, rec["words"] = user_corrections(setup, truth, est, speech, rng)
        plan = plan_dressing(est, setup.planner, corr)
    except PlanError as e:
        rec.update(refused=str(e), success=0.0, time_s=math.nan)
        return rec
    if speech is not None:
        speech.voice.say("I am going to put the sleeve on your arm.")
    scene = build_scene(pose, jacket, plan.axis_m[0], -plan.tangents[0], setup.scene)
    q_ref = plan.quaternions[0]
    thumb = thumb_direction(plan.joints, est["neck"])
    offsets = snag_offsets(thumb)
    base_offset = np.array(plan.offset_m)
    current = plan
    motion_s = 0.0
    tried = iter(SNAG_OFFSETS)
    while True:
        bands = nominal_bands(setup, pose, current, est, q_ref, rng)
        live = BandDetector(bands[DETECTOR_SENSOR], k)
        noise = SENSOR_NOISE[DETECTOR_SENSOR].apply(np.zeros((6000, 3)), 1.0 / setup.execution.control_dt_s, rng)

        try:
            tr = execute(scene, current, est, q_ref, setup.execution, monitor=_live_monitor(live, noise),
                         tracking=_tracking(setup, rng))
        except WorkspaceError as e:
            rec["refused"] = f"workspace: {e}"
            break
        rec["attempts"] += 1
        motion_s += tr.duration_s + setup.execution.settle_s
        rec["stops"].append(tr.stopped)
        arrived = tr.stopped is None or tr.stopped == STOPPED_BY_SPEED_LAW or _in_final_zone(current, tr.s_m[-1])
        if arrived:
            break
        if tr.stopped == "alarm":
            rec["alarms"] += 1
        name = next(tried, None) if tr.stopped == "alarm" and replan else None
        if speech is not None:
            speech.voice.say("Something is wrong. I am trying again." if name else "Something is wrong. Stopping.")
        if name is None:
            break
        rel = base_offset + offsets[name] - current.offset_m
        try:
            current = replan_after_snag(current, float(tr.s_m[-1]), rel, setup.planner)
        except PlanError as e:
            rec["refused"] = f"re-plan: {e}"
            break
        rec["replans"] += 1
    state = sleeve_state(scene, truth)
    if speech is not None:
        speech.voice.say("Finished." if state["success"] else "I could not finish dressing.")
    rec.update(success=state["success"], time_s=motion_s + hri_s, hri_s=hri_s, **{k: v for k, v in state.items()
               if k != "success"})  # fmt: skip
    return rec


def table1(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows per (pose, jacket, hri) and totals per (jacket, hri) and hri: success rate and median time."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in records:
        h = "with HRI" if r["hri"] else "without HRI"
        for key in ((r["pose"], r["jacket"], h), ("all", r["jacket"], h), ("all", "both", h)):
            groups.setdefault(key, []).append(r)
    rows = []
    for (pose, jacket, h), rs in groups.items():
        row: dict[str, Any] = {"pose": pose, "jacket": jacket, "hri": h, "n": len(rs),
                               "successes": int(sum(r["success"] for r in rs))}  # fmt: skip
        row["success"], row["success_ci"] = rate_with_interval([r["success"] for r in rs])
        ok = [r["time_s"] for r in rs if r["success"]]
        row["time_s"], row["time_s_ci"] = median_with_interval(ok) if ok else (math.nan, (math.nan, math.nan))
        row["alarms"] = int(sum(r["alarms"] for r in rs))
        row["recovered"] = int(sum(1 for r in rs if r["replans"] and r["success"]))
        rows.append(row)
    order = {p.name: i for i, p in enumerate(POSES)} | {"all": 99}
    return sorted(rows, key=lambda r: (order[r["pose"]], r["jacket"], r["hri"]))


def table1_markdown(rows: Sequence[dict[str, Any]]) -> str:
    cols = [Column("pose", "pose"), Column("jacket", "jacket"), Column("", "hri"), Column("runs", "n", align="right"),
            Column("success %", "success", 100, 0), Column("dressing time s (median, successes)", "time_s", 1.0, 1),
            Column("alarms", "alarms", align="right"), Column("recovered by re-planning", "recovered", align="right")]
    return interval_table(rows, cols)


# ------------------------------------------------------------------------------------------------ ROC
def roc_run(setup: Setup, pose: ArmPose, jacket: str, seed: int, inject: bool) -> dict[str, Any]:
    """One open-loop run: per sensor its z-scores against the nominal band (stored under ``"_z"``), the injection
    sample (-1 without) and the ground-truth outcome."""
    rng = np.random.default_rng([1000 + seed, POSES.index(pose), JACKETS.index(jacket), int(inject)])
    truth = arm_truth(pose, setup.scene.mannequin)
    est = noisy_joints(truth, MOCAP_STD_M, rng)
    plan = plan_dressing(est, setup.planner)
    q_ref = plan.quaternions[0]
    bands = nominal_bands(setup, pose, plan, est, q_ref, rng)
    scene = build_scene(pose, jacket, plan.axis_m[0], -plan.tangents[0], setup.scene)
    t_inj = float(rng.uniform(0.25, 0.6)) * len(bands[DETECTOR_SENSOR].mean) * setup.execution.control_dt_s
    pull: list[np.ndarray] = []

    def disturb(t: float, sc: Any) -> None:
        if not inject or t < t_inj or sc.tube is None:
            return
        if not pull:  # against the motion where the target is now, fixed from then on (caught on something)
            here = np.asarray(sc.data.mocap_pos[sc.target_mocap])
            tan = plan.tangents[int(np.argmin(np.linalg.norm(plan.waypoints_m - here, axis=1)))]
            pull.append(-INJECT_FORCE_N * tan / len(sc.tube.bottom_rim))
        for b in sc.sleeve_bodies[sc.tube.bottom_rim]:
            sc.data.xfrc_applied[b, :3] = pull[0]

    tr: Trace = execute(scene, plan, est, q_ref, setup.execution, disturb=disturb, tracking=_tracking(setup, rng))
    inj = int(np.searchsorted(tr.t_s, t_inj)) if inject else -1
    valid = int(np.searchsorted(tr.s_m, plan.length_m - FINAL_ZONE_M))
    z = {}
    for s in SENSORS:
        noisy = SENSOR_NOISE[s].apply(tr.signal(s), 1.0 / setup.execution.control_dt_s, rng)
        z[s] = bands[s].z_scores(noisy)[:valid]
    state = sleeve_state(scene, truth)
    return {"pose": pose.name, "jacket": jacket, "seed": seed, "inject": inject, "inject_index": inj,
            "valid_samples": valid, "success": state["success"], "_z": z}  # fmt: skip


def roc_rows(runs: Sequence[dict[str, Any]], dt_s: float) -> list[dict[str, Any]]:
    """Per sensor and ``k``: false alarms per nominal successful run, injected-snag detection and its delay, and
    alarms on physical failures."""
    nominal = [r for r in runs if not r["inject"] and r["success"]]
    physical = [r for r in runs if not r["inject"] and not r["success"]]
    injected = [r for r in runs if r["inject"]]
    rows = []
    for s in SENSORS:
        for k in K_GRID:
            fa = [float(first_alarm(r["_z"][s], k) >= 0) for r in nominal]
            det, delay, early = [], [], 0
            for r in injected:
                z, i0 = r["_z"][s], r["inject_index"]
                if first_alarm(z[:i0], k) >= 0:
                    early += 1
                a = first_alarm(z[i0:], k)
                det.append(float(a >= 0))
                if a >= 0:
                    delay.append(a * dt_s)
            phys = [float(first_alarm(r["_z"][s], k) >= 0) for r in physical]
            row: dict[str, Any] = {"sensor": s, "k": k, "nominal": len(nominal), "injected": len(injected),
                                   "physical": len(physical), "early": early}  # fmt: skip
            row["false_alarm"], row["false_alarm_ci"] = rate_with_interval(fa)
            row["detected"], row["detected_ci"] = rate_with_interval(det)
            row["delay_s"], row["delay_s_ci"] = median_with_interval(delay) if delay else (math.nan, (math.nan,) * 2)
            row["physical_alarm"], row["physical_alarm_ci"] = rate_with_interval(phys)
            rows.append(row)
    return rows


def roc_markdown(rows: Sequence[dict[str, Any]]) -> str:
    cols = [Column("sensor", "sensor"), Column("k (σ)", "k", align="right"),
            Column("false alarms per nominal run %", "false_alarm", 100, 0),
            Column("injected snags detected %", "detected", 100, 0),
            Column("detection delay s (median)", "delay_s", 1.0, 2),
            Column("alarm before the injection", "early", align="right"),
            Column("physical failures alarmed %", "physical_alarm", 100, 0)]  # fmt: skip
    return interval_table(rows, cols)


# ------------------------------------------------------------------------------------------- arm moved
#: The user bends the elbow by this much while the sleeve is on the forearm, over :data:`ARM_MOVE_S`.
ARM_MOVE_DEG = 20.0
ARM_MOVE_S = 1.0


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) the rotation turning direction ``a`` onto ``b`` about their common normal."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    s, c = float(np.linalg.norm(axis)), float(a @ b)
    if s < 1e-12:
        return np.eye(3)
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def arm_moved_run(setup: Setup, pose: ArmPose, jacket: str, seed: int, replan: bool) -> dict[str, Any]:
    """The user bends the elbow :data:`ARM_MOVE_DEG` once the opening has passed the wrist; with ``replan`` the
    robot stops when motion capture shows the new arm and re-plans from where the opening is
    (:func:`~.replan.replan_arm_moved`), without it it carries on along the old plan. Motion capture keeps each
    joint's error (marker placement) across the move. The band detector is off in these runs (only the arm's move
    is under test)."""
    rng = np.random.default_rng([2000 + seed, POSES.index(pose), JACKETS.index(jacket)])
    truth0 = arm_truth(pose, setup.scene.mannequin)
    err = {k: rng.normal(0.0, MOCAP_STD_M, 3) for k in truth0}
    est0 = {k: v + err[k] for k, v in truth0.items()}
    bent = ArmPose(pose.name, pose.elevation_deg, pose.azimuth_deg, pose.elbow_deg + ARM_MOVE_DEG)
    truth1 = arm_truth(bent, setup.scene.mannequin)
    est1 = {k: v + err[k] for k, v in truth1.items()}
    elbow = truth0["elbow"]
    full = _rotation_between(truth0["wrist"] - elbow, truth1["wrist"] - elbow)
    angle = math.acos(max(-1.0, min(1.0, (float(np.trace(full)) - 1) / 2)))
    axis = np.array([full[2, 1] - full[1, 2], full[0, 2] - full[2, 0], full[1, 0] - full[0, 1]])
    axis = axis / max(float(np.linalg.norm(axis)), 1e-12)
    plan = plan_dressing(est0, setup.planner)
    scene = build_scene(pose, jacket, plan.axis_m[0], -plan.tangents[0], setup.scene)
    q_ref = plan.quaternions[0]
    s_wrist = float(plan.arc_m[np.argmin(np.linalg.norm(plan.axis_m - plan.key_points["wrist"], axis=1))])
    dt = setup.execution.control_dt_s
    state = {"t0": -1.0, "i": 0}

    def monitor(i: int, sample: Any) -> str | None:
        t = (state["i"] + i + 1) * dt
        here = np.asarray(scene.data.mocap_pos[scene.target_mocap])
        s_here = float(plan.arc_m[int(np.argmin(np.linalg.norm(plan.waypoints_m - here, axis=1)))])
        if state["t0"] < 0 and s_here >= s_wrist + 0.03:
            state["t0"] = t
        if state["t0"] >= 0:
            u = min(1.0, (t - state["t0"]) / ARM_MOVE_S)
            k = axis * angle * u
            kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
            th = float(np.linalg.norm(k))
            rot = np.eye(3) if th < 1e-12 else (np.eye(3) + math.sin(th) / th * kx
                                                + (1 - math.cos(th)) / th**2 * kx @ kx)  # fmt: skip
            scene.turn_forearm(rot, elbow)
            if u >= 1.0 and replan and state.get("replanned") is None:
                return "arm moved"
        return None

    tr = execute(scene, plan, est0, q_ref, setup.execution, monitor=monitor, tracking=_tracking(setup, rng))
    total = tr.duration_s
    replanned = False
    if tr.stopped == "arm moved":
        state["replanned"] = 1
        state["i"] += len(tr.t_s)
        new = replan_arm_moved(est1, setup.planner, current=plan, s_now_m=float(tr.s_m[-1]))
        tr2 = execute(scene, new, est1, q_ref, setup.execution, monitor=monitor, tracking=_tracking(setup, rng))
        total += tr2.duration_s
        replanned = True
    st = sleeve_state(scene, truth1)
    return {"pose": pose.name, "jacket": jacket, "seed": seed, "replan": replan, "moved": state["t0"] >= 0,
            "replanned": replanned, "success": st["success"], "time_s": total, "cuff_on_arm": st["cuff_on_arm"],
            "armhole_to_shoulder_m": st["armhole_to_shoulder_m"]}  # fmt: skip


def arm_moved_markdown(runs: Sequence[dict[str, Any]]) -> str:
    rows = []
    for replan in (False, True):
        rs = [r for r in runs if r["replan"] == replan]
        if not rs:
            continue
        rate, ci = rate_with_interval([r["success"] for r in rs])
        rows.append({"policy": "re-plan from the new joints" if replan else "carry on with the old plan",
                     "n": len(rs), "success": rate, "success_ci": ci})  # fmt: skip
    cols = [Column("after the elbow bent " + f"{ARM_MOVE_DEG:.0f}°", "policy"), Column("runs", "n", align="right"),
            Column("success %", "success", 100, 0)]
    return interval_table(rows, cols)


# ---------------------------------------------------------------------------------------------- speech
def speech_check(rates: Sequence[int] = (140, 190), repeats: int = 3) -> dict[str, Any]:
    """Each vocabulary word at each rate ``repeats`` times (espeak-ng -> microphone noise -> pocketsphinx), the two
    held-out out-of-vocabulary sets (:data:`~.speech.HELD_OUT_WORDS` and :data:`~.speech.NEIGHBOUR_WORDS`, once per
    rate) and noise that must be refused; which of the recognizer's tests refuses what; and the full pipeline: every
    utterance the recognizer took for a motion word is asked back and answered by the simulated user ("yes" to
    their own word, "no" otherwise), and moves the arm only on a recognized "yes"."""
    from cml.classic.arm_dressing.hri import MOTION_WORDS, VOCABULARY
    from cml.classic.arm_dressing.speech import HELD_OUT_WORDS, NEIGHBOUR_WORDS, Hearing, Recognizer, Voice, microphone

    rng = np.random.default_rng(0)
    voice, rec = Voice(), Recognizer()
    seconds: list[float] = []

    def hear(pcm: np.ndarray) -> Hearing:
        t0 = time.perf_counter()
        h = rec.analyse(pcm)
        seconds.append(time.perf_counter() - t0)
        return h

    def trial(word: str, rate: int, like: str | None = None) -> dict[str, Any]:
        h = hear(microphone(voice.synthesize(word, rate), MIC_SNR_DB, rng))
        return {"word": word, "like": like, "rate": rate, "heard": h.word if h.accepted else None,
                "best": h.word, "confidence": h.confidence, "garbage": h.garbage, "open": h.open,
                "refused_by": list(h.refused_by)}  # fmt: skip

    vocab = [trial(w, r) for w in VOCABULARY for r in rates for _ in range(repeats)]
    oov = [trial(w, r, like) for like, ws in HELD_OUT_WORDS.items() for w in ws for r in rates]
    noise = [hear(np.clip(rng.normal(0, s, 24000), -32768, 32767).astype(np.int16)) for s in (300, 3000, 10000)]
    new = [trial(w, r, like) for like, ws in NEIGHBOUR_WORDS.items() for w in ws for r in rates]
    # The pipeline: the robot asks back every motion word it accepted; the user answers (own noise draws).
    answers = np.random.default_rng(1)
    for t in (*vocab, *oov, *new):
        if t["heard"] in MOTION_WORDS:
            answer = "yes" if t["heard"] == t["word"] else "no"
            h = hear(microphone(voice.synthesize(answer, t["rate"]), MIC_SNR_DB, answers))
            t.update(answered=answer, answer_heard=h.word if h.accepted else None)
        t["moved"] = t["heard"] in MOTION_WORDS and t.get("answer_heard") == "yes"
    rows: list[dict[str, Any]] = []
    for w in VOCABULARY:
        for r in rates:
            hs = [t["heard"] for t in vocab if t["word"] == w and t["rate"] == r]
            rows.append({"word": w, "rate": r, "right": hs.count(w), "refused": hs.count(None),
                         "wrong": [h for h in hs if h is not None and h != w]})  # fmt: skip
    total = sum(int(x["right"]) for x in rows)
    by_rate = {r: sum(int(x["right"]) for x in rows if x["rate"] == r) / (len(VOCABULARY) * repeats) for r in rates}
    conf_vocab = [t["confidence"] for t in vocab if t["best"] == t["word"]]
    conf_other = [t["confidence"] for t in (*oov, *new) if t["best"] is not None]
    return {"rates": list(rates), "repeats": repeats, "rows": rows, "accuracy": total / len(vocab),
            "accuracy_by_rate": by_rate, "utterances": len(vocab), "vocabulary": vocab, "oov": oov, "neighbours": new,
            "oov_refused": sum(t["heard"] is None for t in oov) / max(len(oov), 1),
            "noise_heard": [h.word if h.accepted else None for h in noise],
            "fillers": len(rec.fillers), "open_words": rec.open_words,
            "command_bonus_log10": rec.config.command_bonus_log10, "threshold": rec.config.min_confidence,
            "seconds_per_utterance": float(np.median(seconds)),
            "lowest_vocabulary_confidence": min(conf_vocab, default=math.nan),
            "highest_other_confidence": max(conf_other, default=math.nan)}  # fmt: skip


#: The recognizer's tests as :func:`speech_markdown` names them (:data:`~.speech.LAYERS` but "quiet" and "grammar",
#: which refuse no speech here).
_LAYER_NAMES = {"ratio": "phone-loop ratio", "garbage": "garbage grammar", "open": "open vocabulary"}


def speech_layers(trials: Sequence[dict[str, Any]]) -> dict[str, int]:
    """Utterances among ``trials`` that each test refuses on its own, the three tests before the open-vocabulary
    decoder together, the whole recognizer, and those that did not move the arm through the full pipeline."""
    out = {k: sum(k in t["refused_by"] for t in trials) for k in _LAYER_NAMES}
    out["three"] = sum(bool(set(t["refused_by"]) - {"open"}) for t in trials)
    out["recognizer"] = sum(t["heard"] is None for t in trials)
    out["pipeline"] = sum(not t["moved"] for t in trials)
    return out


def speech_markdown(sp: dict[str, Any]) -> str:
    from cml.classic.arm_dressing.hri import MOTION_WORDS

    head = ["word", *(f"{r} wpm right / refused / wrong" for r in sp["rates"])]
    body = []
    for w in dict.fromkeys(x["word"] for x in sp["rows"]):
        cells = [w]
        for r in sp["rates"]:
            x = next(y for y in sp["rows"] if y["word"] == w and y["rate"] == r)
            cells.append(f"{x['right']} / {x['refused']} / {','.join(x['wrong']) or '-'}")
        body.append(cells)
    groups = [("vocabulary (refused is a miss; last column: motion words that did not move as said)", sp["vocabulary"]),
              ("old held-out, near-homophones", [t for t in sp["oov"] if t["like"]]),
              ("old held-out, unrelated words", [t for t in sp["oov"] if not t["like"]]),
              ("new held-out (one phone from a command)", sp["neighbours"])]  # fmt: skip
    layer_rows = []
    for name, ts in groups:
        n = speech_layers(ts)
        if ts is sp["vocabulary"]:  # the motion words: how many moved the arm their own way
            motion = [t for t in ts if t["word"] in MOTION_WORDS]
            moved = f"{len(motion) - sum(t['moved'] and t['heard'] == t['word'] for t in motion)} of {len(motion)}"
        else:
            moved = str(n["pipeline"])
        layer_rows.append([name, str(len(ts)), *(str(n[k]) for k in _LAYER_NAMES), str(n["three"]),
                           str(n["recognizer"]), moved])  # fmt: skip
    layers = markdown_table(["utterances", "n", *(f"refused by the {v} alone" for v in _LAYER_NAMES.values()),
                             "refused by the first three", "refused by the recognizer (all four)",
                             "did not move the arm (asked back, user answers)"], layer_rows,
                            align=["none", *["right"] * 7])  # fmt: skip

    def taken(ts: Sequence[dict[str, Any]]) -> str:
        bad = [f"{t['word']}@{t['rate']}→{t['heard']}" + (f" ({t['answered']}→{t['answer_heard']})"
               if "answered" in t else "") for t in ts if t["heard"] is not None]  # fmt: skip
        return ", ".join(bad) or "none"

    old_three = [f"{t['word']}@{t['rate']}→{t['best']} (open: {t['open']})" for t in sp["oov"]
                 if t["refused_by"] == ["open"]]  # fmt: skip
    new = sp["neighbours"]
    return (markdown_table(head, body)
            + f"\nRecognized: {sp['accuracy'] * 100:.1f} % of {sp['utterances']} utterances ("
            + ", ".join(f"{v * 100:.1f} % at {r} wpm" for r, v in sp["accuracy_by_rate"].items())
            + f"). Median recognition time {sp['seconds_per_utterance']:.2f} s per utterance (all four decoders).\n\n"
            + layers
            + f"\n\nOld held-out (`HELD_OUT_WORDS`) utterances refused by the recognizer: "
            f"{sum(t['heard'] is None for t in sp['oov'])} of {len(sp['oov'])}; taken for a command: "
            f"{taken(sp['oov'])}. Refused only by the open-vocabulary decoder: {', '.join(old_three) or 'none'}. "
            f"New held-out (`NEIGHBOUR_WORDS`, measured once): {sum(t['heard'] is None for t in new)} of {len(new)} "
            f"refused; taken for a command: {taken(new)}. (In brackets: the simulated user's answer to the "
            f"robot's question → what the robot heard; only a heard \"yes\" moves the arm.) "
            f"White noise heard as: {sp['noise_heard']} (None = refused). Open vocabulary: {sp['open_words']} words, "
            f"commands raised {sp['command_bonus_log10']:g} decades; {sp['fillers']} filler words in the garbage "
            f"grammar. Confidence (log-likelihood ratio per speech frame): lowest of a correctly heard vocabulary "
            f"word {sp['lowest_vocabulary_confidence']:.2f}, highest of an out-of-vocabulary word "
            f"{sp['highest_other_confidence']:.2f}, threshold {sp['threshold']:g}.\n")  # fmt: skip


# ------------------------------------------------------------------------------------------------ figure
def write_figure(path: Path, setup: Setup | None = None) -> None:
    """The planned waypoints and the workspace spheres of pose p01 (3-D, from the code), and the speed law."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cml.classic.arm_dressing.workspace import InteractiveWorkspace

    s = setup or default_setup()
    truth = arm_truth(POSES[0], s.scene.mannequin)
    plan = plan_dressing(truth, s.planner)
    ws = InteractiveWorkspace.around(plan, s.execution.workspace_radius_m)
    fig = plt.figure(figsize=(12, 4.6))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    arm = np.stack([truth[k] for k in ("shoulder", "elbow", "wrist", "fingertip")])
    ax.plot(*plan.axis_m.T, ".-", color="tab:red", ms=3, lw=0.8, label="opening centre path")
    ax.plot(*arm.T, "-", color="saddlebrown", lw=9, alpha=0.35, label="arm (shoulder-elbow-wrist-fingertip)")
    ax.plot(*plan.waypoints_m.T, ".", color="k", ms=3, label="gripper waypoints")
    for name, p in plan.key_points.items():
        ax.text(*p, name, fontsize=8)
    u, v = np.mgrid[0 : 2 * np.pi : 12j, 0 : np.pi : 7j]
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)]) * ws.radius_m
    for c in ws.centres_m[::3]:
        ax.plot_wireframe(c[0] + sphere[0], c[1] + sphere[1], c[2] + sphere[2], color="tab:blue", lw=0.2, alpha=0.4)
    step = max(1, len(plan.waypoints_m) // 8)
    for g, q in zip(plan.waypoints_m[::step], plan.quaternions[::step], strict=True):
        from cml.classic.arm_dressing.planner import _frame_from_quaternion

        r = _frame_from_quaternion(q)
        ax.quiver(*g, *(0.06 * r[:, 0]), color="tab:green")
        ax.quiver(*g, *(0.06 * r[:, 2]), color="tab:purple")
    ax.set_title("pose p01: waypoints, gripper x (green) and z (purple) axes,\nworkspace spheres (every 3rd)")
    ax.set_xlabel("x m")
    ax.set_ylabel("y m")
    ax.set_zlabel("z m")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=12, azim=-35)
    mid = plan.axis_m.mean(axis=0)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid, strict=True):
        setter(c - 0.4, c + 0.4)
    ax2 = fig.add_subplot(1, 2, 2)
    law = s.execution.speed
    d = np.linspace(0, law.slow_m + 0.3, 600)
    ax2.plot(d, law.speed(d), label=f"continuous (d_slow = d_stop + β^(-1/γ) = {law.slow_m:.2f} m)")
    from cml.classic.arm_dressing.speed import SpeedLaw

    printed = SpeedLaw(d_stop_m=law.d_stop_m, d_slow_m=0.5, v_max_mps=law.v_max_mps)
    ax2.plot(d, printed.speed(d), "--", label="as printed with d_slow = 0.5 m (jump)")
    ax2.axvline(law.d_stop_m, color="grey", lw=0.5)
    ax2.set_xlabel("distance to the user's head/torso d (m)")
    ax2.set_ylabel("commanded speed (m/s)")
    ax2.set_title(f"speed law: (1 - α(d)) v_max, β = {law.beta}, γ = {law.gamma}, d_stop = {law.d_stop_m} m")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ------------------------------------------------------------------------------------------------------ CLI
def main(argv: Sequence[str] | None = None) -> int:
    return run_cli("cml-eval-arm-dressing", lambda: _main(argv))


def _main(argv: Sequence[str] | None) -> int:
    parser = argparse.ArgumentParser(prog="cml-eval-arm-dressing", description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder (metrics.json, table.md)")
    parser.add_argument("--repeats", type=int, default=1, help="motion-capture draws per pose, jacket and HRI mode")
    parser.add_argument("--roc-repeats", type=int, default=1, help="open-loop runs per pose and jacket, each kind")
    parser.add_argument("--poses", nargs="*", default=None, help=f"pose names (default all {[p.name for p in POSES]})")
    parser.add_argument("--jackets", nargs="*", default=list(JACKETS), help="jackets (light, stiff)")
    parser.add_argument("--no-hri", action="store_true", help="skip the rows with voice corrections")
    parser.add_argument("--docs", type=Path, default=None, help="also rewrite DOCS/arm_dressing.md's sections")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.roc_repeats < 0:
        raise UserError("--repeats must be >= 1 and --roc-repeats >= 0")
    names = {p.name: p for p in POSES}
    unknown = [p for p in args.poses or [] if p not in names] + [j for j in args.jackets if j not in JACKETS]
    if unknown:
        raise UserError(f"unknown pose or jacket {unknown}; poses: {list(names)}, jackets: {list(JACKETS)}")
    poses = [names[p] for p in args.poses] if args.poses else list(POSES)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    setup = default_setup()
    speech: Speech | None = None
    sp: dict[str, Any] | None = None
    try:
        speech = Speech()
        sp = speech_check()
        print(speech_markdown(sp))
    except UserError as e:  # SpeechUnavailable
        print(f"speech unavailable, HRI rows and the speech check skipped: {e}")
    roc: list[dict[str, Any]] = []
    for pose in poses:
        for jacket in args.jackets:
            for seed in range(args.roc_repeats):
                for inject in (False, True):
                    roc.append(roc_run(setup, pose, jacket, seed, inject))
                    r = roc[-1]
                    print(f"open loop {pose.name} {jacket} seed {seed} {'injected' if inject else 'nominal '}: "
                          f"success {r['success']:.0f}, max z " + ", ".join(f"{s} {np.max(r['_z'][s]):.1f}"
                                                                            for s in SENSORS), flush=True)
    roc_tab = roc_rows(roc, setup.execution.control_dt_s) if roc else []
    roc_md = roc_markdown(roc_tab) if roc_tab else "(no ROC runs)\n"
    print(roc_md)
    k_live = live_threshold(roc_tab) if roc_tab else DETECTOR_K
    print(f"live detector: {DETECTOR_SENSOR} at k = {k_live:g} "
          f"({'chosen on the open-loop runs above' if roc_tab else 'the paper default, no ROC runs'})\n")
    records = []
    for pose in poses:
        for jacket in args.jackets:
            for seed in range(args.repeats):
                for hri in (False, True):
                    if hri and (args.no_hri or speech is None):
                        continue
                    r = dress(setup, pose, jacket, seed, hri, speech, k=k_live)
                    records.append(r)
                    print(f"{pose.name} {jacket} seed {seed} {'HRI' if hri else '   '}: success {r['success']:.0f} "
                          f"time {r['time_s']:.1f} s attempts {r['attempts']} alarms {r['alarms']} "
                          f"words {[_heard(w) for w in r['words']]} {r['refused'] or ''}", flush=True)  # fmt: skip
    t_table = time.perf_counter() - t0
    rows = table1(records)
    t1_md = table1_markdown(rows)
    print(t1_md)
    replan = replan_summary(records)
    print(replan)
    moved: list[dict[str, Any]] = []
    for pose in poses:
        for jacket in args.jackets:
            for seed in range(args.repeats):
                for policy in (False, True):
                    moved.append(arm_moved_run(setup, pose, jacket, seed, policy))
                    m = moved[-1]
                    print(f"arm moved {pose.name} {jacket} seed {seed} {'re-plan' if policy else 'carry on'}: "
                          f"success {m['success']:.0f}", flush=True)
    moved_md = arm_moved_markdown(moved)
    print(moved_md)
    seconds = time.perf_counter() - t0
    result = {"mocap_std_m": MOCAP_STD_M, "detector": {"sensor": DETECTOR_SENSOR, "k": k_live,
              "window": DETECTOR_WINDOW, "band_repeats": BAND_REPEATS}, "table1": rows, "records": records,
              "roc": roc_tab, "roc_runs": [{k: v for k, v in r.items() if k != "_z"} for r in roc],
              "arm_moved": moved, "speech": sp, "seconds": seconds, "table_seconds": t_table}  # fmt: skip
    (out / "metrics.json").write_text(json.dumps(json_safe(result), indent=1))
    (out / "table.md").write_text(t1_md + "\n" + roc_md + "\n" + replan + "\n" + moved_md)
    if args.docs is not None:
        doc = args.docs / "arm_dressing.md"
        command = (f"cml-eval-arm-dressing --repeats {args.repeats} --roc-repeats {args.roc_repeats}"
                   + (f" --poses {' '.join(args.poses)}" if args.poses else "")
                   + (" --no-hri" if args.no_hri else ""))  # fmt: skip
        head = (f"`{command}`: {len(records)} dressing runs, {len(roc)} open-loop runs and {len(moved)} arm-moved "
                f"runs, {seconds:.0f} s on this machine. Live detector: {DETECTOR_SENSOR} at k = {k_live:g}.")
        text = doc.read_text()
        text = replace_block(text, "arm-dressing-table1", f"{head}\n\n{t1_md}")
        text = replace_block(text, "arm-dressing-roc", roc_md)
        text = replace_block(text, "arm-dressing-replan", replan)
        text = replace_block(text, "arm-dressing-arm-moved", moved_md)
        if sp is not None:
            text = replace_block(text, "arm-dressing-speech", speech_markdown(sp))
        doc.write_text(text)
        write_figure(args.docs / "arm_dressing_plan.png", setup)
        print(f"rewrote the generated sections of {doc} and {args.docs / 'arm_dressing_plan.png'}")
    print(f"\nwrote {out / 'metrics.json'} and {out / 'table.md'} ({seconds:.0f} s)")
    return 0


def live_threshold(rows: Sequence[dict[str, Any]]) -> float:
    """The ``k`` of :data:`K_GRID` at which the live sensor best separates injected snags from nominal runs on the
    open-loop runs: the largest Youden index (detected share minus false-alarm share; ties to the larger ``k``)."""
    mine = [r for r in rows if r["sensor"] == DETECTOR_SENSOR and r["nominal"] and r["injected"]]
    if not mine:
        return DETECTOR_K
    best = max(mine, key=lambda r: (float(r["detected"]) - float(r["false_alarm"]), float(r["k"])))
    return float(best["k"])


def replan_summary(records: Sequence[dict[str, Any]]) -> str:
    """How many runs the detector stopped, how many re-planning brought to the shoulder, and the other outcomes."""
    alarmed = [r for r in records if r["alarms"]]
    recovered = [r for r in alarmed if r["success"]]
    clean = [r for r in records if not r["alarms"]]
    refused = [r for r in records if r["refused"]]
    body = [
        ["runs", str(len(records))],
        ["runs with no alarm", f"{len(clean)} ({sum(r['success'] for r in clean):.0f} succeeded)"],
        ["runs the detector stopped at least once", str(len(alarmed))],
        ["... of which re-planning brought the sleeve to the shoulder", str(len(recovered))],
        ["... which would have ended at the first alarm without re-planning", str(len(alarmed))],
        ["re-plans tried (back off 0.05 m, then up / thumb / both)", str(sum(r["replans"] for r in records))],
        ["plans refused", str(len(refused))],
    ]
    return markdown_table(["re-planning", "count"], body)


if __name__ == "__main__":
    raise SystemExit(main())
