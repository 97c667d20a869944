"""Cloth tubes: shape checks, ring/angle indexing, a held rim stays put while the tube falls, it collides with a leg,
and the trousers compile with their grippers, welds and seam."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from cml.robot.sim.tube import (
    MATERIALS,
    TrousersSpec,
    TubeMaterial,
    TubeSpec,
    equality_force,
    gripper_mjcf,
    make_trousers,
    make_tube,
    material,
    rim_welds,
    trousers_mjcf,
    tube_flexcomp,
)

WORLD = """<mujoco><compiler autolimits="true"/>
<option timestep="0.01" solver="CG" integrator="discrete" iterations="30"/>
<worldbody>{body}</worldbody><equality>{eq}</equality></mujoco>"""


def test_spec_and_material_refuse_bad_values() -> None:
    with pytest.raises(ValueError, match="radius_top_m"):
        TubeSpec(radius_top_m=0.0)
    with pytest.raises(ValueError, match="length_m"):
        TubeSpec(length_m=math.nan)
    with pytest.raises(ValueError, match="n_around"):
        TubeSpec(n_around=3)
    with pytest.raises(ValueError, match="density_kg_m2"):
        TubeMaterial("x", -1.0, 1e7, 0.2, 1e-4, 1e-3, 0.5)
    with pytest.raises(ValueError, match="unknown tube material"):
        material("silk")
    with pytest.raises(ValueError, match="axis"):
        make_tube(TubeSpec(), axis=(0.0, 0.0, 0.0))
    assert len(MATERIALS) >= 3


def test_vertices_are_indexed_by_ring_and_angle() -> None:
    spec = TubeSpec(radius_top_m=0.1, radius_bottom_m=0.05, length_m=0.4, n_around=8, ring_spacing_m=0.1)
    tube = make_tube(spec, origin_m=(0.0, 0.0, 1.0), axis=(0.0, 0.0, -1.0))
    assert tube.n_rings == 5 and tube.num_vertices == 40
    top, bottom = tube.vertices[tube.top_rim], tube.vertices[tube.bottom_rim]
    np.testing.assert_allclose(top[:, 2], 1.0)
    np.testing.assert_allclose(bottom[:, 2], 0.6)
    np.testing.assert_allclose(np.linalg.norm(top[:, :2], axis=1), 0.1)
    np.testing.assert_allclose(np.linalg.norm(bottom[:, :2], axis=1), 0.05)
    np.testing.assert_allclose(tube.vertices[tube.vertex(0, 0)], [0.1, 0.0, 1.0], atol=1e-12)  # angle 0 along +x
    np.testing.assert_allclose(tube.vertices[tube.vertex(2, 2)], [0.0, -0.075, 0.8], atol=1e-12)  # 90 degrees: axis x u
    assert tube.vertex(1, 8) == tube.vertex(1, 0)
    # Every vertex is used and every triangle joins neighbouring rings.
    assert set(np.unique(tube.triangles)) == set(range(40))
    rings = tube.triangles // 8
    assert np.all(rings.max(1) - rings.min(1) == 1)


def _held_horizontal_tube(
    obstacle: str, mat: str = "light"
) -> tuple[mujoco.MjModel, mujoco.MjData, np.ndarray, np.ndarray]:
    tube = make_tube(TubeSpec(length_m=0.4, ring_spacing_m=0.05), origin_m=(0.0, 0.0, 1.0), axis=(0.0, -1.0, 0.0))
    grip = np.array([0.0, 0.0, 1.0])
    welds, names = rim_welds("g", grip, "sleeve", tube, tube.top_rim)
    body = gripper_mjcf("g", grip) + tube_flexcomp(tube, material(mat), "sleeve") + obstacle
    m = mujoco.MjModel.from_xml_string(WORLD.format(body=body, eq=welds))
    d = mujoco.MjData(m)
    ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, n) for n in names])
    return m, d, tube.top_rim, ids


def test_tube_held_by_its_top_rim_hangs_under_gravity() -> None:
    droop = {}
    for mat in MATERIALS:
        m, d, top, ids = _held_horizontal_tube("", mat)
        mujoco.mj_forward(m, d)
        rest = np.array(d.flexvert_xpos)
        for _ in range(100):
            mujoco.mj_step(m, d)
        v = np.array(d.flexvert_xpos)
        assert np.all(np.isfinite(v))
        assert np.abs(v[top] - rest[top]).max() < 0.01  # the held rim stays put
        far = np.argmin(rest[:, 1])
        droop[mat] = rest[far, 2] - v[far, 2]
        # The wrist sensor carries the tube's weight: mostly vertical, about m g.
        mass = float(m.body_mass[m.flex_vertbodyid[: len(v)]].sum())
        f = equality_force(m, d, ids)
        assert abs(abs(f[2]) - mass * 9.81) < 0.5 * mass * 9.81
        assert abs(f[2]) > np.linalg.norm(f[:2])
    # The free end falls. How far in these 0.5 s depends on the MuJoCo release: the stiff tube sagged more than 5 mm
    # with 4.0.1 and 4.0 mm with 4.2.0 (light 11 cm, medium 5.5 cm with 4.2.0); the ordering below is the stronger
    # check.
    assert min(droop.values()) > 0.002
    assert droop["light"] > droop["medium"] > droop["stiff"]  # the more so the lighter and softer the cloth


def test_tube_collides_with_a_capsule_leg_instead_of_passing_through() -> None:
    # A horizontal capsule under the tube's free half: the tube drapes over it.
    leg = '<geom type="capsule" fromto="-0.3 -0.3 0.86 0.3 -0.3 0.86" size="0.04"/>'
    m, d, _, _ = _held_horizontal_tube(leg)
    for _ in range(100):
        mujoco.mj_step(m, d)
    v = np.array(d.flexvert_xpos)
    dist = np.hypot(v[:, 1] + 0.3, v[:, 2] - 0.86)
    assert dist.min() > 0.04 - 0.003  # no vertex inside the leg
    near = np.abs(v[:, 1] + 0.3) < 0.05
    assert v[near, 2].min() > 0.86  # the cloth over the leg rests on it rather than hanging below it


def test_trousers_compile_and_their_grippers_carry_them() -> None:
    tr = make_trousers(TrousersSpec(), waist_centre_m=(0.0, 0.0, 1.0))
    body, eq = trousers_mjcf(tr, material("stiff"))
    assert len(tr.weld_names["left"]) == tr.legs["left"].n_around and tr.seam_names
    m = mujoco.MjModel.from_xml_string(WORLD.format(body=body, eq=eq))
    d = mujoco.MjData(m)
    mocap = {s: int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, tr.gripper_names[s])])
             for s in ("left", "right")}
    for i in range(60):
        for s in mocap:
            d.mocap_pos[mocap[s]] = tr.gripper_pos_m[s] + np.array([0.0, 0.0, 0.2 * (i + 1) / 60])
        mujoco.mj_step(m, d)
    n = tr.legs["left"].num_vertices
    adr = {s: int(m.flex_vertadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, tr.flex_names[s])])
           for s in ("left", "right")}
    for s in ("left", "right"):
        rim = d.flexvert_xpos[adr[s] + tr.legs[s].top_rim]
        np.testing.assert_allclose(rim.mean(0), tr.gripper_pos_m[s] + [0, 0, 0.2], atol=0.02)  # lifted with it
        assert np.all(np.isfinite(d.flexvert_xpos[adr[s]: adr[s] + n]))
    # The seam keeps the two legs together at the crotch.
    a = d.flexvert_xpos[adr["left"] + tr.legs["left"].vertex(1, tr.legs["left"].n_around // 2)]
    b = d.flexvert_xpos[adr["right"] + tr.legs["right"].vertex(1, tr.legs["right"].n_around // 2)]
    assert np.linalg.norm(a - b) < tr.spec.rim_gap_m + 0.02
