"""The seated mannequin: dimension checks, the MJCF compiles, its sites are the analytic joints, cloth meets it."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from cml.robot.sim.mannequin import (
    JOINT_NAMES,
    SIDES,
    MannequinPose,
    MannequinSpec,
    joint_positions,
    mannequin_mjcf,
    sample_pose,
    sample_spec,
    site_positions,
)


def _compile(spec: MannequinSpec, pose: MannequinPose) -> tuple[mujoco.MjModel, mujoco.MjData]:
    xml = f"<mujoco><worldbody>{mannequin_mjcf(spec, pose)}</worldbody></mujoco>"
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


@pytest.mark.parametrize("field", ["seat_height_m", "thigh_length_m", "leg_radius_m", "hand_length_m"])
@pytest.mark.parametrize("bad", [0.0, -0.1, math.nan, math.inf])
def test_spec_refuses_non_positive_or_non_finite_sizes(field: str, bad: float) -> None:
    with pytest.raises(ValueError, match=field):
        MannequinSpec(**{field: bad})


def test_spec_refuses_overlapping_legs_and_bad_scale() -> None:
    with pytest.raises(ValueError, match="hip_width_m"):
        MannequinSpec(hip_width_m=0.05)
    with pytest.raises(ValueError, match="scale"):
        MannequinSpec().scaled(0.0)


def test_pose_refuses_non_finite_angles() -> None:
    with pytest.raises(ValueError, match="knee_flex_rad_left"):
        MannequinPose(knee_flex_rad_left=math.nan)


def test_scaled_multiplies_every_dimension() -> None:
    a, b = MannequinSpec(), MannequinSpec().scaled(1.1)
    assert b.shin_length_m == pytest.approx(1.1 * a.shin_length_m)
    ja, jb = joint_positions(a, MannequinPose()), joint_positions(b, MannequinPose())
    shin_a = np.linalg.norm(ja["mannequin_left_ankle"] - ja["mannequin_left_knee"])
    shin_b = np.linalg.norm(jb["mannequin_left_ankle"] - jb["mannequin_left_knee"])
    assert shin_b == pytest.approx(1.1 * shin_a)


def test_joint_geometry_follows_the_conventions() -> None:
    spec = MannequinSpec()
    j = joint_positions(spec, MannequinPose())  # thighs horizontal forwards, shins vertical
    for side, sx in (("left", 1.0), ("right", -1.0)):
        hip, knee, ankle = (j[f"mannequin_{side}_{k}"] for k in ("hip", "knee", "ankle"))
        assert np.sign(hip[0]) == sx  # the left side is +x
        np.testing.assert_allclose(knee - hip, [0, -spec.thigh_length_m, 0], atol=1e-12)
        np.testing.assert_allclose(ankle - knee, [0, 0, -spec.shin_length_m], atol=1e-12)
        assert j[f"mannequin_{side}_toe"][1] < ankle[1]  # toes forwards (towards -y)
        assert j[f"mannequin_{side}_toe"][2] < j[f"mannequin_{side}_heel"][2]  # feet point down by default


def test_sites_match_the_analytic_joints_over_sampled_bodies_and_poses() -> None:
    rng = np.random.default_rng(3)
    for _ in range(3):
        spec, pose = sample_spec(rng), sample_pose(rng)
        m, d = _compile(spec, pose)
        sites = site_positions(m, d)
        truth = joint_positions(spec, pose)
        expected = {f"mannequin_{s}_{k}" for s in SIDES for k in JOINT_NAMES}
        assert expected <= set(sites)
        for k in expected:
            np.testing.assert_allclose(sites[k], truth[k], atol=1e-5)


def test_right_arm_follows_the_shoulder_elevation() -> None:
    spec = MannequinSpec()
    hanging = joint_positions(spec, MannequinPose(shoulder_elevation_rad=0.0, elbow_flex_rad=0.0))
    raised = joint_positions(spec, MannequinPose(shoulder_elevation_rad=math.radians(30), elbow_flex_rad=0.0))
    s = hanging["mannequin_right_shoulder"]
    for j in (hanging, raised):
        assert np.linalg.norm(j["mannequin_right_elbow"] - s) == pytest.approx(spec.upper_arm_length_m)
    up = raised["mannequin_right_elbow"] - s
    assert math.degrees(math.acos(-up[2] / np.linalg.norm(up))) == pytest.approx(30.0)


def test_falling_cloth_rests_on_the_thigh_instead_of_passing_through() -> None:
    spec, pose = MannequinSpec(), MannequinPose()
    j = joint_positions(spec, pose)
    knee = j["mannequin_left_knee"]
    top = knee[2] + spec.thigh_radius_m + 0.05
    xml = f"""<mujoco><option timestep="0.01" integrator="discrete" solver="CG"/><worldbody>
      {mannequin_mjcf(spec, pose)}
      <flexcomp name="patch" type="grid" count="4 4 1" spacing="0.03 0.03 0.03" pos="{knee[0]} {knee[1] + 0.2} {top}"
                radius="0.003" dim="2" mass="0.02"><edge equality="false"/>
        <elasticity young="5e6" thickness="1e-4" elastic2d="both"/></flexcomp>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    for _ in range(100):
        mujoco.mj_step(m, d)
    v = d.flexvert_xpos
    hip = j["mannequin_left_hip"]
    axis = (knee - hip) / np.linalg.norm(knee - hip)
    t = np.clip((v - hip) @ axis, 0.0, np.linalg.norm(knee - hip))
    dist = np.linalg.norm(v - (hip + t[:, None] * axis), axis=1)
    assert v[:, 2].max() < top - 0.01  # it fell
    assert dist.min() > spec.thigh_radius_m - 0.002  # and lies on the thigh, not inside or below it
