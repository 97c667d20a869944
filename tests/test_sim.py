"""Garment world: meshes, folds, safety check, pick-place, rendering ground truth, determinism."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from cml.data.tables import FLIP_INDICES, LANDMARK_NAMES, NO_CATEGORY, category_index
from cml.robot.interface import Robot, WorkspaceError
from cml.robot.sim.garments import GARMENT_TYPES, make_garment
from cml.robot.sim.states import Fold, apply_folds, fold_vertices, geometric_state, state_folds
from cml.robot.sim.world import GraspError, carry_path

SLOT = {n: i for i, n in enumerate(LANDMARK_NAMES)}


def _sha(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


# ------------------------------------------------------------------------------------------------ garments
@pytest.mark.parametrize("kind", GARMENT_TYPES)
def test_flat_landmarks_sit_where_their_names_say(kind: str) -> None:
    g = make_garment(kind, spacing_m=0.05)
    v = g.vertices
    y_lo, y_hi = v[:, 1].min(), v[:, 1].max()
    lm = {LANDMARK_NAMES[k]: v[i] for k, i in enumerate(g.landmark_vertex) if i >= 0}
    # Image-left (DeepFashion) = x < 0; left and right are mirror images through the flip table.
    for k, vid in enumerate(g.landmark_vertex):
        if vid < 0:
            continue
        name = LANDMARK_NAMES[k]
        assert (v[vid, 0] < 0) == name.startswith("left"), name
        mirror = v[g.landmark_vertex[FLIP_INDICES[k]]]
        np.testing.assert_allclose(mirror[:2], [-v[vid, 0], v[vid, 1]], atol=1e-9)
    if g.category_type == 0:  # upper body
        assert set(lm) == {"left_collar", "right_collar", "left_sleeve", "right_sleeve", "left_hem", "right_hem"}
        assert lm["left_hem"][1] == pytest.approx(y_lo)
        assert lm["left_collar"][1] > lm["left_sleeve"][1] > lm["left_hem"][1]
        assert abs(lm["left_collar"][0]) < abs(lm["left_sleeve"][0])  # collar inside the shoulders
        if kind != "tank":  # sleeve cuffs are the outermost points of a flat top
            assert abs(lm["left_sleeve"][0]) > 0.9 * np.abs(v[:, 0]).max()
    elif g.category_type == 1:  # lower body
        assert set(lm) == {"left_waistline", "right_waistline", "left_hem", "right_hem"}
        assert lm["left_waistline"][1] == pytest.approx(y_hi)
        assert lm["left_hem"][1] == pytest.approx(y_lo)
    else:  # towel: four corners in the collar and hem slots
        assert set(lm) == {"left_collar", "right_collar", "left_hem", "right_hem"}
        assert lm["left_collar"][:2] == pytest.approx([v[:, 0].min(), y_hi])
        assert lm["right_hem"][:2] == pytest.approx([v[:, 0].max(), y_lo])


def test_categories_follow_deepfashion() -> None:
    expected = {"tee": "Tee", "long_sleeve": "Sweater", "tank": "Tank", "shorts": "Shorts", "trousers": "Jeans",
                "skirt": "Skirt"}  # fmt: skip
    for kind, name in expected.items():
        assert make_garment(kind, spacing_m=0.06).category == category_index(name)
    towel = make_garment("towel", spacing_m=0.06)
    assert towel.category == NO_CATEGORY and towel.category_type == 2


def test_mesh_is_a_valid_sheet() -> None:
    g = make_garment("tee", spacing_m=0.04)
    a, b, c = (g.vertices[g.triangles[:, k], :2] for k in range(3))
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    assert np.all(cross > 0)  # counter-clockwise, front towards +z
    assert np.array_equal(np.unique(g.triangles), np.arange(g.num_vertices))
    with pytest.raises(ValueError, match="unknown garment type 'hat'"):
        make_garment("hat")


# --------------------------------------------------------------------------------------------------- folds
def test_fold_is_rigid_on_the_flap_and_stacks_layers() -> None:
    g = make_garment("towel", spacing_m=0.05)
    fold = Fold((0.0, -0.05), (0.0, -1.0), under=False)
    v = fold_vertices(g.vertices, fold, layer_m=0.006)
    s = (g.vertices[:, 1] + 0.05) * -1.0
    far = s > 0.02  # beyond the wrap zone: a mirror image one layer up
    np.testing.assert_allclose(v[far, 1], -0.05 + s[far] - np.pi * 0.003, atol=1e-9)
    np.testing.assert_allclose(v[far, 2], 0.006, atol=1e-12)
    assert np.all(v[s <= 0] == g.vertices[s <= 0])
    under = fold_vertices(g.vertices, Fold((0.0, -0.05), (0.0, -1.0), under=True), layer_m=0.006)
    np.testing.assert_allclose(under[far, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(under[s <= 0, 2], 0.006, atol=1e-12)


def test_named_states_move_the_right_landmarks() -> None:
    g = make_garment("tee", spacing_m=0.05)
    hem = [SLOT["left_hem"], SLOT["right_hem"]]
    collar = [SLOT["left_collar"], SLOT["right_collar"]]
    v = geometric_state(g, "folded_hem")
    lv = g.landmark_vertex
    assert np.all(v[lv[hem], 1] > g.vertices[lv[hem], 1] + 0.1)  # hem corners went up under the body
    np.testing.assert_allclose(v[lv[collar]], g.vertices[lv[collar]] + [0, 0, v[lv[collar], 2][0]], atol=1e-12)
    with pytest.raises(ValueError, match="needs physics"):
        state_folds(g, "crumbled")
    assert len(state_folds(g, "folded_sleeves")) == 2 and apply_folds(g.vertices, []).shape == g.vertices.shape


# ----------------------------------------------------------------------------------------------- the world
@pytest.fixture(scope="module")
def towel_world():  # type: ignore[no-untyped-def]
    from cml.robot.sim.world import GarmentWorld

    w = GarmentWorld(make_garment("towel", spacing_m=0.05))
    yield w
    w.close()


def test_out_of_workspace_pick_place_is_refused_before_moving(towel_world) -> None:  # type: ignore[no-untyped-def]
    from cml.robot.sim.world import GraspError

    w = towel_world
    w.reset("flat", settle_s=0.0)
    before, t0 = w.vertices(), w.sim_time_s
    with pytest.raises(WorkspaceError, match=r"pick_xyz \(0\.000, -0\.700, 0\.000\) m is outside the workspace"):
        w.pick_place(np.array([0.0, -0.7, 0.0]), np.array([0.0, 0.0, 0.0]), 0.1)
    with pytest.raises(GraspError, match="no cloth within"):
        w.pick_place(np.array([0.5, 0.5, 0.0]), np.array([0.0, 0.0, 0.0]), 0.1)
    assert w.sim_time_s == t0 and np.array_equal(w.vertices(), before)
    assert isinstance(w, Robot)


def test_pick_place_moves_the_grasped_landmark_to_the_target(towel_world) -> None:  # type: ignore[no-untyped-def]
    w = towel_world
    w.reset("flat", settle_s=0.0)
    slot = SLOT["right_hem"]
    pick = w.landmarks_xyz()[slot]
    target = pick + np.array([0.12, -0.08, 0.0])
    w.pick_place(pick, target, lift_m=0.08)
    assert w.last_pick is not None and w.last_pick.landmark == slot
    assert np.linalg.norm(w.landmarks_xyz()[slot] - target) < 0.02


def test_the_grasp_takes_the_cloth_under_the_fingers_not_a_pucker_beside_them(towel_world) -> None:  # type: ignore[no-untyped-def]
    """A pick at a visible corner closes on the corner even when the cloth 2-6 cm beside it stands higher (the
    earlier rule, the highest vertex within the grasp radius, took the pucker); a layer lying over the corner is
    what the fingers meet first; beside the cloth they close on the nearest edge vertex."""
    w = towel_world
    w.reset("flat", settle_s=0.0)
    corner = int(w.garment.landmark_vertex[SLOT["right_hem"]])
    v = w.vertices()
    d = np.linalg.norm(v[:, :2] - v[corner, :2], axis=1)
    radius, w.grasp_radius_m = w.grasp_radius_m, 0.06  # the 5 cm mesh's neighbours inside the radius
    try:
        puckered = v.copy()
        beside = np.flatnonzero((d > 0.02) & (d < w.grasp_radius_m))
        assert beside.size > 0
        puckered[beside, 2] += 0.03
        w.set_vertices(puckered)
        assert w.grasp_vertex(v[corner]) == corner
    finally:
        w.grasp_radius_m = radius
    over = v.copy()  # a vertex from 8-12 cm away laid over the corner, 1 cm above it
    flap = int(np.flatnonzero((d > 0.08) & (d < 0.12))[0])
    over[flap] = v[corner] + [0.003, 0.003, 0.01]
    w.set_vertices(over)
    assert w.grasp_vertex(v[corner]) == flap
    w.set_vertices(v)
    outward = np.sign(v[corner, :2] - v[:, :2].mean(axis=0))
    assert w.grasp_vertex(v[corner] + np.array([*(0.012 * outward), 0.0])) == corner  # just beyond the corner


def test_pick_place_pair_lays_two_landmarks_at_once_and_refuses_before_moving(towel_world) -> None:  # type: ignore[no-untyped-def]
    w = towel_world
    w.reset("flat", settle_s=0.0)
    lm = w.landmarks_xyz()
    a, b = SLOT["left_hem"], SLOT["right_hem"]
    targets = lm[[a, b]] + np.array([0.05, -0.08, 0.0])  # the towel laid 9 cm farther by both hem corners
    before_v, before_t = w.vertices(), w.sim_time_s
    with pytest.raises(GraspError, match="same cloth vertex"):
        w.pick_place_pair(lm[[a, a]], targets, (0.08, 0.08), arc=True)
    with pytest.raises(WorkspaceError, match="apart"):  # the second carry crosses the first
        w.pick_place_pair(lm[[a, b]], lm[[b, a]], (0.0, 0.0), arc=True)
    with pytest.raises(WorkspaceError, match="outside the workspace"):
        w.pick_place_pair(lm[[a, b]], targets + [0.0, 0.0, 1.0], (0.08, 0.08), arc=True)
    assert w.sim_time_s == before_t and np.array_equal(w.vertices(), before_v)
    w.pick_place_pair(lm[[a, b]], targets, (0.08, 0.08), arc=True)
    after = w.landmarks_xyz()
    assert np.linalg.norm(after[[a, b], :2] - targets[:, :2], axis=1).max() < 0.02
    assert w.last_pick is not None and w.last_pick.landmark == a


def test_an_arc_carry_flips_around_the_midpoint_and_lands_at_the_target(towel_world) -> None:  # type: ignore[no-untyped-def]
    start, end = np.array([0.1, 0.2, 0.002]), np.array([0.1, -0.1, 0.002])
    arc = carry_path(start, end, lift_m=0.15, arc=True)  # lift = half the distance: a semicircle
    mid = 0.5 * (start + end)
    np.testing.assert_allclose(np.linalg.norm(arc - mid, axis=1), 0.15, atol=1e-9)  # as far from the fold line
    np.testing.assert_allclose(arc[[0, -1]], [start, end], atol=1e-12)
    assert np.allclose(arc[:, 0], 0.1) and arc[:, 2].max() == pytest.approx(0.152)
    box = carry_path(start, end, lift_m=0.15)
    np.testing.assert_allclose(box[1], [0.1, 0.2, 0.152])  # the box goes straight up first
    w = towel_world
    w.reset("flat", settle_s=0.0)
    slot = SLOT["right_hem"]
    pick = w.landmarks_xyz()[slot]
    target = pick + np.array([0.0, -0.12, 0.0])
    w.pick_place(pick, target, lift_m=0.06, arc=True)
    assert np.linalg.norm(w.landmarks_xyz()[slot] - target) < 0.02


def test_rendered_pixels_agree_with_projected_points(towel_world) -> None:  # type: ignore[no-untyped-def]
    w = towel_world
    w.reset("flat", settle_s=0.0)
    for cam in ("top", "oblique"):
        obs = w.observe(cam)
        assert obs.mask is not None and obs.landmarks_px is not None and obs.mask.any()
        uv, z = obs.project(w.vertices())
        ys, xs = np.nonzero(obs.mask)
        # The drawn silhouette spans the projected mesh (within a pixel plus the sheet's radius).
        assert abs(xs.min() - uv[:, 0].min()) < 2.0 and abs(xs.max() - uv[:, 0].max()) < 2.0, cam
        assert abs(ys.min() - uv[:, 1].min()) < 2.0 and abs(ys.max() - uv[:, 1].max()) < 2.0, cam
        inner = np.abs(w.vertices()[:, :2]).max(1) < 0.12
        for (u, v), depth in zip(uv[inner][:20], z[inner][:20], strict=True):
            assert obs.mask[int(round(v)), int(round(u))]
            assert obs.depth[int(round(v)), int(round(u))] == pytest.approx(depth, abs=4e-3)
        lm_uv, _ = obs.project(np.nan_to_num(obs.landmarks_xyz))
        has = w.garment.has_landmark
        np.testing.assert_allclose(obs.landmarks_px[has], lm_uv[has], atol=1e-3)
        assert np.array_equal(obs.landmarks_visible, has.astype(np.uint8)), cam


def test_intrinsics_are_configurable() -> None:
    from cml.robot.sim.scene import DEFAULT_CAMERAS
    from cml.robot.sim.world import GarmentWorld

    cam = DEFAULT_CAMERAS[0].with_size(200, 150).with_focal(300.0)
    np.testing.assert_allclose(cam.intrinsics, [[300, 0, 99.5], [0, 300, 74.5], [0, 0, 1]])
    w = GarmentWorld(make_garment("towel", spacing_m=0.06), cameras=(cam,))
    try:
        obs = w.observe("top", depth=False)
        assert obs.rgb.shape == (150, 200, 3)
        np.testing.assert_allclose(obs.intrinsics, cam.intrinsics)
    finally:
        w.close()


def test_folded_hem_hides_the_hem_landmarks() -> None:
    from cml.robot.sim.world import GarmentWorld

    w = GarmentWorld(make_garment("tee", spacing_m=0.05))
    try:
        w.reset("folded_hem", settle_s=0.0)
        vis = w.observe("top", depth=False, mask=False).landmarks_visible
        assert vis is not None
        assert vis[SLOT["left_hem"]] == 0 and vis[SLOT["right_hem"]] == 0
        assert np.all(vis[[SLOT[n] for n in ("left_collar", "right_collar", "left_sleeve", "right_sleeve")]] == 1)
        w.reset("folded_sleeves", settle_s=0.0)
        vis = w.observe("top", depth=False, mask=False).landmarks_visible
        assert vis is not None and vis[SLOT["left_sleeve"]] == 0 and vis[SLOT["right_sleeve"]] == 0
        assert vis[SLOT["left_hem"]] == 1
        # The same fold laid on top instead of tucked under leaves the hem in view.
        hem_over = [Fold(f.point_m, f.normal, under=False) for f in state_folds(w.garment, "folded_hem")]
        w.set_vertices(apply_folds(w.garment.vertices, hem_over) + [0, 0, 0.0021])
        vis = w.observe("top", depth=False, mask=False).landmarks_visible
        assert vis is not None and vis[SLOT["left_hem"]] == 1 and vis[SLOT["right_hem"]] == 1
    finally:
        w.close()


def test_same_seed_same_hashes() -> None:
    from cml.robot.sim.world import GarmentWorld

    def run(seed: int) -> tuple[str, str]:
        w = GarmentWorld(make_garment("towel", spacing_m=0.06))
        try:
            w.reset("crumbled", seed=seed)
            return _sha(w.vertices()), _sha(w.observe("oblique", depth=False, mask=False).rgb)
        finally:
            w.close()

    first = run(7)
    assert run(7) == first
    assert run(8)[0] != first[0]


def test_reset_forgets_the_history(towel_world) -> None:  # type: ignore[no-untyped-def]
    w = towel_world
    w.reset("crumbled", seed=3)
    first = _sha(w.vertices())
    w.pick_place(w.vertices()[0], np.array([0.1, 0.1, 0.0]), lift_m=0.05)
    w.reset("crumbled", seed=3)
    assert _sha(w.vertices()) == first


def test_hanging_holds_two_points_and_the_rest_hangs_below() -> None:
    from cml.robot.sim.world import GarmentWorld

    w = GarmentWorld(make_garment("towel", spacing_m=0.06))
    try:
        w.reset("hanging")
        v = w.vertices()
        held = [w.garment.points["corner_top_left"], w.garment.points["corner_top_right"]]
        grippers = np.array(w.data.mocap_pos[:2])
        np.testing.assert_allclose(v[held], grippers, atol=0.01)
        assert np.all(v[:, 2] <= grippers[:, 2].max() + 0.01)
        assert v[:, 2].min() > 0.3  # hanging free, above the table
        obs = w.observe("front", depth=False, mask=False)
        assert obs.landmarks_visible is not None and obs.landmarks_px is not None
        assert obs.landmarks_visible[SLOT["left_collar"]] == 1
        assert obs.landmarks_px[SLOT["left_collar"], 0] < obs.landmarks_px[SLOT["right_collar"], 0]  # image-left
        with pytest.raises(ValueError, match="unknown camera 'side'"):
            w.observe("side")
        with pytest.raises(ValueError, match="unknown state 'ironed'"):
            w.reset("ironed")
    finally:
        w.close()


def test_steep_cameras_keep_the_top_view_orientation() -> None:
    """A top camera tilted a few degrees in any direction still shows the world's +x to the right and +y up (the
    realistic generator's CTU scene tilts its camera so; 1.1 turned those images by the tilt's direction)."""
    from cml.robot.sim.scene import STEEP_VIEW_DEG, CameraSpec
    from cml.robot.sim.synth import _framing

    for azimuth in np.linspace(0.0, 2 * np.pi, 12, endpoint=False):
        pos = (0.05 * np.cos(azimuth), 0.05 * np.sin(azimuth), 1.0)  # about 3 degrees off the vertical
        axes = CameraSpec("tilted", pos, (0.0, 0.0, 0.0), 45.0).xyaxes()
        assert axes[0] > 0.99 and axes[4] > 0.99  # image right ~ +x, image up ~ +y
    rng = np.random.default_rng(0)
    for _ in range(50):
        cam = _framing(rng, "top", np.zeros(3), 0.6, 320, 240, front=False)
        forward = np.subtract(cam.lookat_m, cam.pos_m)
        assert abs(forward[2]) / np.linalg.norm(forward) > np.cos(np.deg2rad(STEEP_VIEW_DEG))
        assert cam.xyaxes()[4] > 0.99
    # Cameras farther from the vertical keep +z up: the oblique default is unchanged.
    oblique = CameraSpec("oblique", (0.3, -0.95, 1.0), (0.0, 0.0, 0.0), 50.0).xyaxes()
    assert abs(oblique[2]) < 1e-12 and oblique[5] > 0  # image right horizontal, image up has a +z component


def test_flat_landmarks_stay_visible_at_grazing_angles() -> None:
    """Where a depth-buffer test breaks down (the sheet is nearly edge-on), the ray cast still sees the landmarks."""
    from cml.robot.sim.scene import CameraSpec
    from cml.robot.sim.world import GarmentWorld

    low = CameraSpec("low", (0.0, -1.5, 0.12), (0.0, 0.0, 0.0), 40.0, 320, 240)  # about 4.5 degrees elevation
    w = GarmentWorld(make_garment("tee", spacing_m=0.05), cameras=(low,))
    try:
        w.reset("flat", settle_s=0.0)
        obs = w.observe("low", depth=False, mask=False)
        assert obs.landmarks_visible is not None
        assert np.array_equal(obs.landmarks_visible, w.garment.has_landmark.astype(np.uint8))
    finally:
        w.close()


def test_visibility_rule_other_cloth_hides_own_triangles_do_not() -> None:
    """Hidden = the first hit before the landmark is a flex element not adjacent to it."""
    import mujoco

    from cml.robot.sim.render import landmark_visibility, point_on_triangles
    from cml.robot.sim.world import GarmentWorld

    g = make_garment("towel", spacing_m=0.05)
    w = GarmentWorld(g)
    try:
        vid = int(g.landmark_vertex[SLOT["right_collar"]])
        tris = {vid: g.triangles[np.any(g.triangles == vid, axis=1)]}
        # A flap laid over the corner: the first hit is cloth that does not touch the landmark.
        w.set_vertices(apply_folds(g.vertices, [Fold((0.1, 0.0), (-1.0, 0.0), under=False)]) + [0.0, 0.0, 0.0021])
        cam = w.data.cam_xpos[0].copy()
        vec = w.vertices()[vid] - cam
        dist = float(np.linalg.norm(vec))
        t = mujoco.mj_rayFlex(w.model, w.data, 0, 0, 0, 1, 0, 0, cam, vec / dist, np.zeros(1, np.int32))
        hit = cam + t * vec / dist
        assert 0 <= t < dist - 2e-3 and not point_on_triangles(hit, w.vertices()[tris[vid]])
        assert not landmark_visibility(w.model, w.data, cam, np.array([vid]), tris)[0]
        # A hit on one of the landmark's own triangles counts as seeing it.
        own = w.vertices()[tris[vid]]
        assert point_on_triangles(own[0].mean(0), own) and not point_on_triangles(own[0].mean(0) + [0, 0, 0.01], own)
    finally:
        w.close()


# ------------------------------------------------------------------------------------------ the motion check
def _garbage(rng: np.random.Generator, bad_kind: str) -> object:
    """One garbage value of ``bad_kind`` for a point (``xyz``) or a scalar (``speed``, ``lift``, ``dwell``)."""
    junk: list[object] = ["0.1", "abc", b"\x00", None, {"x": 0.1}, object(), 1j, True, [0.1, "0", 0.2],
                          np.array(["0", "0", "0"]), np.zeros(3, complex), np.ones(3, bool), 10**400]  # fmt: skip
    if bad_kind == "xyz":
        shapes = [(2,), (4,), (1, 3), (3, 1), (), (0,), (3, 3)]
        choice = int(rng.integers(6))
        if choice == 0:  # not finite
            p = rng.uniform(-0.3, 0.3, 3)
            p[rng.integers(3)] = rng.choice([np.nan, np.inf, -np.inf])
            return p if rng.random() < 0.5 else p.tolist()
        if choice == 1:  # outside the box on one axis
            p = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(0.0, 0.7)])
            axis = int(rng.integers(3))
            if axis < 2:
                p[axis] = rng.choice([-1.0, 1.0]) * rng.uniform(0.6001, 50.0)
            else:
                p[axis] = rng.choice([rng.uniform(-5.0, -1e-4), rng.uniform(0.8001, 5.0)])
            return p
        if choice == 2:  # wrong shape
            return rng.uniform(-0.1, 0.1, shapes[int(rng.integers(len(shapes)))])
        if choice == 3:  # wrong dtype
            return rng.choice([np.zeros(3, complex), np.ones(3, bool), np.array(["0", "0", "0"]),
                               np.array([0.0, None, 0.0], dtype=object)])  # fmt: skip
        if choice == 4:
            return junk[int(rng.integers(len(junk)))]
        return [0.1, 0.1]  # a ragged or short sequence
    limit = {"speed": 1.0, "lift": 0.5, "dwell": 10.0}[bad_kind]
    choice = int(rng.integers(4))
    if choice == 0:
        return float(rng.choice([np.nan, np.inf, -np.inf]))
    if choice == 1:  # too fast / too high / too long
        return float(limit * rng.uniform(1.0001, 100.0))
    if choice == 2:  # zero or negative (zero is a valid lift and dwell)
        return float(-rng.uniform(1e-6, 5.0)) if bad_kind != "speed" or rng.random() < 0.5 else 0.0
    return junk[int(rng.integers(len(junk)))] if rng.random() < 0.7 else rng.uniform(0.1, 0.2, int(rng.integers(2, 4)))


def _garbage_command(rng: np.random.Generator, cloth: np.ndarray) -> tuple[str, str, tuple[object, ...], float]:
    """A command that would run (a pick on the cloth, targets inside the box) with one part made garbage.

    Returns:
        ``(method, what was spoiled, positional arguments, robot speed for pick_place)``.
    """
    pick = cloth[int(rng.integers(len(cloth)))] + [0.0, 0.0, rng.uniform(0.0, 0.05)]
    place = np.array([*rng.uniform(-0.5, 0.5, 2), 0.0])
    lift, speed = float(rng.uniform(0.0, 0.3)), float(rng.uniform(0.05, 1.0))
    if rng.random() < 0.5:
        bad = str(rng.choice(["pick", "place", "lift", "speed", "carry", "no_cloth"]))
        p: dict[str, object] = {"pick": pick, "place": place, "lift": lift, "speed": speed}
        if bad in ("pick", "place"):
            p[bad] = _garbage(rng, "xyz")
        elif bad in ("lift", "speed"):
            p[bad] = _garbage(rng, bad)
        elif bad == "carry":  # every point inside, the lifted carry above the box
            z = rng.uniform(0.4, 0.8)
            p["place"], p["lift"] = np.array([*place[:2], z]), float(rng.uniform(0.8 - z + 1e-3, 0.5))
        else:  # inside the box, but no cloth within the grasp radius
            p["pick"] = np.array([rng.choice([-1, 1]) * rng.uniform(0.45, 0.6), rng.uniform(-0.6, 0.6), 0.0])
        return "pick_place", bad, (p["pick"], p["place"], p["lift"]), p["speed"]  # type: ignore[return-value]
    bad = str(rng.choice(["target", "gripper", "targets", "speed", "dwell"]))
    moves: object = {0: place + [0.0, 0.0, 0.2], 1: place + [0.05, 0.0, 0.3]}
    dwell: object = float(rng.uniform(0.0, 1.0))
    if bad == "target":
        moves = {**moves, int(rng.integers(2)): _garbage(rng, "xyz")}  # type: ignore[dict-item]
    elif bad == "gripper":  # alone in the dict: 0.0 and True would merge with the valid keys 0 and 1
        moves = {rng.choice(np.array([2, -1, 7, "0", 0.0, True, None], dtype=object)): place}
    elif bad == "targets":
        moves = rng.choice(np.array([[], "up", None, (place,), {}, np.zeros((2, 3))], dtype=object))
    elif bad == "speed":
        speed = _garbage(rng, "speed")  # type: ignore[assignment]
    else:
        dwell = _garbage(rng, "dwell")
    return "move_grippers", bad, (moves, speed, dwell), 1.0


def test_ten_thousand_garbage_commands_are_refused_before_anything_moves() -> None:
    """Random commands with one part made garbage (NaN, inf, outside the box, too fast, wrong shape or dtype,
    strings, unknown grippers): every one raises WorkspaceError and leaves simulator time, cloth, grippers and
    grasps exactly as they were."""
    from cml.robot.sim.world import GarmentWorld

    w = GarmentWorld(make_garment("towel", spacing_m=0.06))
    rng = np.random.default_rng(2024)
    try:
        w.reset("flat", settle_s=0.0)
        d = w.data
        t0, cloth, qvel, mocap, eq = w.sim_time_s, w.vertices(), d.qvel.copy(), d.mocap_pos.copy(), d.eq_active.copy()
        refused: dict[str, int] = {}
        for _ in range(10_000):
            method, bad, args, speed_mps = _garbage_command(rng, cloth)
            w.speed_mps = speed_mps
            with pytest.raises(WorkspaceError):
                getattr(w, method)(*args)
            refused[bad] = refused.get(bad, 0) + 1
            # cheap: the few arrays a command could have touched
            assert w.sim_time_s == t0 and np.array_equal(d.flexvert_xpos[: len(cloth)], cloth), (method, bad, args)
            assert np.array_equal(d.qvel, qvel) and np.array_equal(d.mocap_pos, mocap)
            assert np.array_equal(d.eq_active, eq)
        assert sum(refused.values()) == 10_000 and min(refused.values()) > 500, refused  # every kind, often
        # the same world still executes a good command (nothing above was refused for another reason)
        w.speed_mps = 1.0
        w.pick_place(cloth[0], cloth[0] + [0.05, 0.0, 0.0], lift_m=0.05)
        assert w.sim_time_s > t0
    finally:
        w.close()


def test_the_two_gripper_command_moves_the_hanging_garment() -> None:
    from cml.robot.sim.world import GarmentWorld

    w = GarmentWorld(make_garment("towel", spacing_m=0.06))
    try:
        w.reset("hanging")
        held = [w.garment.points["corner_top_left"], w.garment.points["corner_top_right"]]
        start = w.gripper_positions()
        t0 = w.sim_time_s
        # a pick under the hanging towel closes on cloth 0.75 m up, whose carry would leave the box: refused
        top = w.vertices()[w.garment.points["top_centre"]]
        assert top[2] > 0.7
        with pytest.raises(WorkspaceError, match=r"pick_place path waypoint 1 .* z=0\.8"):
            w.pick_place(np.array([top[0], top[1], 0.0]), np.array([0.0, 0.0, 0.0]), lift_m=0.1)
        assert w.sim_time_s == t0
        w.move_grippers({0: start[0] + [0.05, 0.1, 0.0], 1: start[1] + [-0.05, 0.1, 0.0]}, speed_mps=0.5)
        # both held corners came along, and the grippers arrived together
        np.testing.assert_allclose(w.vertices()[held], [start[0] + [0.05, 0.1, 0], start[1] + [-0.05, 0.1, 0]],
                                   atol=0.01)  # fmt: skip
        steps = np.ceil(np.hypot(0.05, 0.1) / (0.5 * 0.01))  # 0.5 m/s in 0.01 s steps, then the 0.1 s dwell
        assert w.sim_time_s - t0 == pytest.approx(steps * 0.01 + 0.1, abs=1e-9)
    finally:
        w.close()


@pytest.mark.parametrize("kind", ["tee", "tank", "trousers", "skirt"])
def test_two_layer_garments_are_sewn_at_the_seams_and_open_at_the_openings(kind: str) -> None:
    from cml.robot.sim.garments import OPENINGS, boundary_loop, make_garment, two_layer

    single = make_garment(kind, spacing_m=0.05)
    sewn = two_layer(single)
    n = single.num_vertices
    assert sewn.layers == 2 and sewn.back_vertex is not None and sewn.back_vertex.shape == (n,)
    np.testing.assert_array_equal(sewn.landmark_vertex, single.landmark_vertex)  # landmarks stay on the front
    shared = sewn.back_vertex == np.arange(n)
    loop = boundary_loop(single.triangles)
    assert set(np.flatnonzero(shared)) <= set(loop.tolist())  # only outline vertices are shared
    for a, b in OPENINGS[kind]:
        for end in (a, b):
            assert shared[single.points[end]], (kind, end)  # an opening ends on the seam
    # Every front triangle has a back twin with the opposite winding, over the same (x, y).
    front, back = sewn.triangles[: len(single.triangles)], sewn.triangles[len(single.triangles) :]
    np.testing.assert_array_equal(back[:, ::-1], sewn.back_vertex[front])
    np.testing.assert_allclose(sewn.vertices[sewn.back_vertex, :2], single.vertices[:, :2])
    assert np.all(sewn.vertices[n:, 2] < 0) and np.all(sewn.vertices[:n][~shared, 2] > 0)
    # The sewn garment's outline is its seams plus two copies of every opening: each opening is a hole between
    # the panels, so the sewn surface has exactly as many boundary loops as the garment has openings.
    edges = np.concatenate([sewn.triangles[:, [0, 1]], sewn.triangles[:, [1, 2]], sewn.triangles[:, [2, 0]]])
    key, counts = np.unique(np.sort(edges, axis=1), axis=0, return_counts=True)
    assert counts.max() == 2
    boundary = key[counts == 1]
    parent = {int(v): int(v) for v in boundary.ravel()}

    def find(v: int) -> int:
        while parent[v] != v:
            v = parent[v]
        return v

    for a, b in boundary:
        parent[find(int(a))] = find(int(b))
    assert len({find(v) for v in parent}) == len(OPENINGS[kind])


def _covers(xy: np.ndarray, triangles: np.ndarray, point: tuple[float, float]) -> bool:
    """Whether ``point`` lies inside any of the (x, y) triangles."""
    a, b, c = (xy[triangles[:, i]] for i in range(3))
    q = np.asarray(point)

    def cross(u: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        return (v[:, 0] - u[:, 0]) * (w[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (w[:, 0] - u[:, 0])

    qq = np.broadcast_to(q, a.shape)
    s1, s2, s3 = cross(a, b, qq), cross(b, c, qq), cross(c, a, qq)
    return bool(np.any(((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))))


@pytest.mark.parametrize("kind", ["tee", "long_sleeve", "tank"])
def test_a_sewn_tops_back_neckline_is_cut_higher_than_its_front(kind: str) -> None:
    from cml.robot.sim.garments import _arc_inside, boundary_loop, make_garment, two_layer

    single = make_garment(kind, spacing_m=0.05)
    sewn = two_layer(single, back_neck_depth=0.25)
    n = single.num_vertices
    assert sewn.back_vertex is not None
    np.testing.assert_array_equal(sewn.vertices[:n, :2], single.vertices[:, :2])  # the front is as cut
    left, right = single.points["left_collar"], single.points["right_collar"]
    neck = _arc_inside(boundary_loop(single.triangles), left, right)
    top = single.vertices[[left, right], 1].mean()
    front_y = single.vertices[neck, 1]
    back_y = sewn.vertices[sewn.back_vertex[neck], 1]
    np.testing.assert_allclose(top - back_y, 0.25 * (top - front_y), atol=1e-9)
    np.testing.assert_allclose(sewn.vertices[sewn.back_vertex[neck], 0], single.vertices[neck, 0])
    # Looking through the front neckline one sees the back panel: its deepest point is covered by back triangles.
    deepest = single.vertices[neck[np.argmin(front_y)], :2]
    hole = (float(deepest[0]), float(0.5 * (deepest[1] + top)))  # halfway up the front neckline, on its axis
    front, back = sewn.triangles[: len(single.triangles)], sewn.triangles[len(single.triangles) :]
    assert not _covers(sewn.vertices[:, :2], front, hole)
    assert _covers(sewn.vertices[:, :2], back, hole)

    # The stretch never folds a back triangle over: each keeps its twin's orientation, and none is squashed more
    # than the neckline itself (a triangle at a collar corner shrinks with the neckline's depth there).
    def area(tri: np.ndarray) -> np.ndarray:
        a, b, c = (sewn.vertices[tri[:, i], :2] for i in range(3))
        return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))

    assert np.all(area(front) > 0)
    assert np.min(-area(back) / area(front)) >= 0.99 * 0.25


def test_the_back_neckline_applies_to_tops_only_and_is_checked() -> None:
    from cml.robot.sim.garments import make_garment, two_layer

    trousers = make_garment("trousers", spacing_m=0.05)
    np.testing.assert_array_equal(two_layer(trousers, back_neck_depth=0.3).vertices, two_layer(trousers).vertices)
    with pytest.raises(ValueError, match="back_neck_depth"):
        two_layer(make_garment("tee", spacing_m=0.05), back_neck_depth=0.0)


def _edges_through_triangles(v: np.ndarray, triangles: np.ndarray) -> int:
    """How many mesh edges pass through a triangle they are not part of: cloth that went through cloth."""
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    e = np.unique(np.sort(e, 1), axis=0)
    p, d = v[e[:, 0]], v[e[:, 1]] - v[e[:, 0]]
    a = v[triangles[:, 0]]
    e1, e2 = v[triangles[:, 1]] - a, v[triangles[:, 2]] - a
    h = np.cross(d[:, None], e2[None])  # (E, T, 3): the segment against every triangle (Moller-Trumbore)
    det = np.einsum("etk,tk->et", h, e1)
    inv = np.where(np.abs(det) > 1e-12, 1.0 / np.where(det == 0.0, 1.0, det), 0.0)
    r = p[:, None] - a[None]
    u = np.einsum("etk,etk->et", r, h) * inv
    q = np.cross(r, e1[None])
    w = np.einsum("ek,etk->et", d, q) * inv
    t = np.einsum("tk,etk->et", e2, q) * inv
    hit = (inv != 0.0) & (u > 0) & (w > 0) & (u + w < 1) & (t > 0) & (t < 1)
    own = (e[:, 0, None, None] == triangles[None]).any(-1) | (e[:, 1, None, None] == triangles[None]).any(-1)
    return int((hit & ~own).sum())


@pytest.mark.parametrize("flap", ["under", "over"])
@pytest.mark.parametrize(("garment", "state", "seeds"), [
    # The flap starts one fold diameter (3 cm) from the body and falls onto it (or the body onto it). At the plain
    # 10 ms step part of it fell through the body (about 30 edges across it).
    ("trousers", "folded_waist", (0, 1)),
    # Two folds made at once: the second sleeve started above the first fold's round, about 10 cm up, and fell
    # through the torso (6-25 edges on these seeds). Made one at a time, each over the cloth where it lands, these
    # seeds have none (over seeds 0-19, 5 still have 2-13 edges near the fold line: docs/sim.md).
    ("long_sleeve", "folded_sleeves", (1, 2, 3)),
])  # fmt: skip
def test_a_staged_fold_keeps_its_flap_on_its_side(garment: str, state: str, seeds: tuple[int, ...], flap: str) -> None:
    from cml.robot.manipulation.evaluate import build_world, reset_world

    world = build_world(garment)
    try:
        for seed in seeds:
            reset_world(world, state, seed, flap)
            assert _edges_through_triangles(world.vertices(), world.garment.triangles) == 0, (flap, seed)
    finally:
        world.close()


def test_a_fold_laid_over_lands_on_the_cloth_beneath_it() -> None:
    # A second fold over a settled first one: laid over the whole garment's top (the first fold's round) it would
    # start far above the cloth it lands on; with ``local_top_m`` it starts one diameter above that cloth.
    g = make_garment("towel", spacing_m=0.05)
    v = g.vertices.copy()
    v[g.vertices[:, 0] < -0.2, 2] = 0.08  # a tall ridge far from where the flap lands
    fold = Fold((0.2, 0.0), (1.0, 0.0), under=False)
    flap = g.vertices[:, 0] > 0.2 + np.pi * 0.01
    plain = fold_vertices(v, fold, layer_m=0.02)
    local = fold_vertices(v, fold, layer_m=0.02, local_top_m=0.05)
    assert flap.sum() > 5  # it lies flat mirrored about the fold's axis, one radius (0.01) above the top used:
    assert np.allclose(plain[flap, 2], 2 * (0.08 + 0.01)) and np.allclose(local[flap, 2], 2 * 0.01)
    flat = fold_vertices(g.vertices, fold, 0.02)  # on a flat sheet the local top is the top: nothing changes
    assert np.array_equal(fold_vertices(g.vertices, fold, 0.02, local_top_m=0.05), flat)


def test_a_towel_stays_one_sheet() -> None:
    from cml.robot.sim.garments import make_garment, two_layer

    towel = make_garment("towel", spacing_m=0.05)
    assert two_layer(towel) is towel and towel.layers == 1


def test_garbage_pair_commands_are_refused_before_anything_moves() -> None:
    """``pick_place_pair`` with one part made garbage (a pick, a place or a lift of one gripper, the speed, or not
    one entry per gripper): every one raises WorkspaceError and nothing moves."""
    from cml.robot.sim.world import GarmentWorld

    w = GarmentWorld(make_garment("towel", spacing_m=0.06))
    rng = np.random.default_rng(7)
    try:
        w.reset("flat", settle_s=0.0)
        d = w.data
        t0, cloth, mocap, eq = w.sim_time_s, w.vertices(), d.mocap_pos.copy(), d.eq_active.copy()
        refused: dict[str, int] = {}
        for _ in range(1000):
            picks = [cloth[0], cloth[-1]]
            places: list[object] = [cloth[0] + [0.0, 0.05, 0.0], cloth[-1] + [0.0, 0.05, 0.0]]
            lifts: list[object] = [0.05, 0.0]
            w.speed_mps = 1.0
            bad = str(rng.choice(["pick", "place", "lift", "speed", "count"]))
            k = int(rng.integers(2))
            if bad == "pick":
                picks[k] = _garbage(rng, "xyz")  # type: ignore[call-overload]
            elif bad == "place":
                places[k] = _garbage(rng, "xyz")
            elif bad == "lift":
                lifts[k] = _garbage(rng, "lift")
            elif bad == "speed":
                w.speed_mps = _garbage(rng, "speed")  # type: ignore[assignment]
            else:
                picks = rng.choice(np.array([[], [cloth[0]], [cloth[0]] * 3, "ab", None, 0.1], dtype=object))
            with pytest.raises(WorkspaceError):
                w.pick_place_pair(picks, places, lifts, arc=True)  # type: ignore[arg-type]
            refused[bad] = refused.get(bad, 0) + 1
            assert w.sim_time_s == t0 and np.array_equal(d.flexvert_xpos[: len(cloth)], cloth), (bad, picks, places)
            assert np.array_equal(d.mocap_pos, mocap) and np.array_equal(d.eq_active, eq)
        assert min(refused.values()) > 100, refused
        w.speed_mps = 1.0
        w.pick_place_pair(np.stack([cloth[0], cloth[-1]]), np.stack([cloth[0], cloth[-1]]) + [0.0, 0.05, 0.0],
                          (0.05, 0.0), arc=True)  # fmt: skip
        assert w.sim_time_s > t0
    finally:
        w.close()
