"""The manipulation decision: success, landmark placement with either ordering, stretching, the policy's limits."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cml.data.tables import NUM_LANDMARKS
from cml.robot.manipulation.analysis import Analysis, garment_contour, make_view
from cml.robot.manipulation.config import StretchConfig, load_config
from cml.robot.manipulation.policy import CommandRefused, Decision, check_command, decide
from cml.robot.manipulation.templates import Template, align_template, load_templates

BOUNDS = (np.array([-0.6, -0.6]), np.array([0.6, 0.6]))


@pytest.fixture(scope="module")
def config() -> StretchConfig:
    return load_config()[0]


@pytest.fixture(scope="module")
def towel() -> Template:
    return load_templates()["none"]


def analysis_of(config: StretchConfig, landmarks_xy: np.ndarray, certain: np.ndarray, category: str = "none",
                prob: float = 0.95) -> Analysis:  # fmt: skip
    """An analysis of a garment whose outline is the landmarks' bounding box."""
    view = make_view(config)
    lo, hi = np.nanmin(landmarks_xy, axis=0), np.nanmax(landmarks_xy, axis=0)
    mask = np.zeros((view.height_px, view.width_px), bool)
    (u0, v1), (u1, v0) = view.to_view_px(np.stack([lo, hi]))
    mask[int(v0):int(v1) + 1, int(u0):int(u1) + 1] = True
    contour = garment_contour(mask)
    px = view.to_view_px(np.nan_to_num(landmarks_xy))
    u = np.where(certain, 1e-5, 1e-2)
    return Analysis(view, np.eye(3), np.zeros((view.height_px, view.width_px, 3), np.uint8), mask, contour,
                    np.array([u0, v0, u1, v1]), float(np.prod(hi - lo)), 0.5 * (lo + hi), px,
                    np.nan_to_num(landmarks_xy), u, certain, category, prob, prob >= config.class_limit)  # fmt: skip


def flat(template: Template, angle: float = 0.3, shift: tuple[float, float] = (0.05, -0.04)) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return template.points_m @ np.array([[c, -s], [s, c]]).T + np.asarray(shift)


def test_a_garment_matching_its_template_is_a_success(config: StretchConfig, towel: Template) -> None:
    xy = flat(towel)
    d = decide(analysis_of(config, xy, towel.relevant), {"none": towel}, config, np.random.default_rng(0), BOUNDS)
    assert d.mode == "success" and d.pick_xyz is None
    assert np.nanmax(d.errors_m) < 1e-9


@pytest.mark.parametrize("ordering", ["paper", "gain"])
def test_a_misplaced_landmark_is_placed_at_its_target(config: StretchConfig, towel: Template, ordering: str) -> None:
    xy = flat(towel)
    moved = xy.copy()
    moved[7] += [0.0, 0.12]  # right_hem folded up
    cfg = replace(config, ordering=ordering, robust_alignment=True)
    d = decide(analysis_of(cfg, moved, towel.relevant), {"none": towel}, cfg, np.random.default_rng(0), BOUNDS)
    assert d.mode == "place" and d.landmark == 7
    assert d.pick_xyz is not None and d.place_xyz is not None
    assert np.allclose(d.pick_xyz[:2], moved[7]) and np.allclose(d.place_xyz[:2], xy[7], atol=1e-9)
    pick, place = check_command(d, cfg)
    assert pick[2] == place[2] == cfg.plane_z_m


def test_gain_ordering_avoids_the_placement_that_drags_the_alignment(config: StretchConfig) -> None:
    """Two landmarks off: the paper places the most certain one at a target computed from a template dragged by
    the other misplaced landmark; ours picks the placement after which the re-aligned template fits best."""
    tee = load_templates()["Tee"]
    xy = flat(tee, 0.0, (0.0, 0.0))
    off = xy.copy()
    off[6] += [0.0, 0.25]  # left hem folded far up
    off[3] += [0.03, 0.0]  # right sleeve a little out
    certain = tee.relevant
    a = analysis_of(config, off, certain, "Tee")
    a = replace(a, uncertainty_m2=np.where(np.arange(NUM_LANDMARKS) == 3, 1e-6, 1e-5))  # the sleeve most certain
    paper = decide(a, {"Tee": tee}, replace(config, ordering="paper"), np.random.default_rng(0), BOUNDS)
    ours = decide(a, {"Tee": tee}, replace(config, ordering="gain"), np.random.default_rng(0), BOUNDS)
    assert paper.landmark == 3 and ours.landmark == 6


def test_hidden_landmarks_make_the_policy_stretch(config: StretchConfig, towel: Template) -> None:
    xy = flat(towel, 0.0, (0.0, 0.0))
    certain = towel.relevant.copy()
    certain[[6, 7]] = False  # hem under a fold
    rng = np.random.default_rng(0)
    a = analysis_of(config, xy, certain)
    for stretch in ("random", "directed"):
        d = decide(a, {"none": towel}, replace(config, stretch=stretch), rng, BOUNDS)
        assert d.mode == "stretch" and stretch in d.reason
        pull = d.place_xyz[:2] - d.pick_xyz[:2]  # type: ignore[index]
        assert np.linalg.norm(pull) == pytest.approx(config.pull_m)
        assert np.dot(pull, d.pick_xyz[:2] - a.centre_xy_m) > 0  # type: ignore[index]  # outward
    # directed: the far side from where the template expects the hidden hem, pulled away from it
    assert d.pick_xyz[1] > 0.1 and pull[1] > 0.9 * config.pull_m  # type: ignore[index]


def test_uncertain_category_stretches_and_a_lost_garment_stops(config: StretchConfig, towel: Template) -> None:
    xy = flat(towel)
    a = analysis_of(config, xy, towel.relevant, prob=0.2)
    assert decide(a, {"none": towel}, config, np.random.default_rng(0), BOUNDS).mode == "stretch"
    lost = replace(a, contour_px=np.zeros((0, 2)), area_m2=0.0)
    assert decide(lost, {"none": towel}, config, np.random.default_rng(0), BOUNDS).mode == "lost"


def test_pulls_stay_inside_the_workspace(config: StretchConfig, towel: Template) -> None:
    xy = flat(towel, 0.0, (0.0, 0.38))  # the garment near the far edge
    certain = towel.relevant.copy()
    certain[[6, 7]] = False
    d = decide(analysis_of(config, xy, certain), {"none": towel}, replace(config, stretch="directed"),
               np.random.default_rng(0), BOUNDS)  # fmt: skip
    assert d.place_xyz is not None and d.place_xyz[1] <= 0.6 - config.edge_margin_m + 1e-9


@pytest.mark.parametrize(
    ("pick", "place", "why"),
    [((0.0, 0.0, 0.0), (np.nan, 0.1, 0.0), "finite"), ((0.0, 0.0, 0.0), (1.5, 0.0, 0.0), "pull"),
     ((0.0, 0.0, 0.0), (0.001, 0.0, 0.0), "pull")],
)  # fmt: skip
def test_the_policy_refuses_commands_outside_its_limits(config: StretchConfig, pick: tuple, place: tuple,
                                                        why: str) -> None:  # fmt: skip
    d = Decision("stretch", np.array(pick), np.array(place), -1, "", np.zeros((8, 2)), np.zeros(8), 0.0)
    with pytest.raises(CommandRefused, match=why):
        check_command(d, config)
    with pytest.raises(CommandRefused):
        check_command(replace(d, mode="success"), config)


def test_placement_target_is_the_aligned_template(config: StretchConfig, towel: Template) -> None:
    xy = flat(towel)
    assert np.allclose(align_template(towel, xy, towel.relevant), xy, atol=1e-12, equal_nan=True)


def test_a_landmark_beyond_the_workspace_edge_is_not_picked(config: StretchConfig, towel: Template) -> None:
    xy = flat(towel, 0.0, (0.3, 0.0))
    moved = xy.copy()
    moved[1] += [0.1, 0.0]  # right_collar pulled out past x = 0.6
    moved[7] += [0.0, 0.1]  # right_hem misplaced, inside the box
    cfg = replace(config, robust_alignment=True)
    d = decide(analysis_of(cfg, moved, towel.relevant), {"none": towel}, cfg, np.random.default_rng(0), BOUNDS)
    assert moved[1, 0] > 0.6 and d.mode == "place" and d.landmark == 7
    assert d.pick_xyz is not None and np.all(np.abs(d.pick_xyz[:2]) <= 0.6)


def test_pair_placement_takes_the_worst_other_landmark_along(config: StretchConfig, towel: Template) -> None:
    xy = flat(towel)
    moved = xy.copy()
    moved[7] += [0.0, 0.12]  # right_hem folded up ...
    moved[6] += [0.0, 0.05]  # ... and left_hem 5 cm
    cfg = replace(config, ordering="gain", robust_alignment=True, pair_placement=True)
    d = decide(analysis_of(cfg, moved, towel.relevant), {"none": towel}, cfg, np.random.default_rng(0), BOUNDS)
    assert d.mode == "place" and d.landmark == 7 and d.partner == 6
    assert d.partner_pick_xyz is not None and d.partner_place_xyz is not None
    assert np.allclose(d.partner_pick_xyz[:2], moved[6]) and np.allclose(d.partner_place_xyz[:2], d.aligned_m[6])
    assert d.partner_lift_m > 0  # misplaced: carried like a placement
    check_command(d, cfg)
    # one hand when pair placement is off, and when the only other landmarks lie within pair_min_distance_m
    single = decide(analysis_of(config, moved, towel.relevant), {"none": towel}, replace(cfg, pair_placement=False),
                    np.random.default_rng(0), BOUNDS)  # fmt: skip
    assert single.landmark == 7 and single.partner == -1 and single.partner_pick_xyz is None
    far = replace(cfg, pair_min_distance_m=2.0)
    d2 = decide(analysis_of(far, moved, towel.relevant), {"none": towel}, far, np.random.default_rng(0), BOUNDS)
    assert d2.landmark == 7 and d2.partner == -1


def test_a_partner_in_place_is_held_and_a_bad_partner_refused(config: StretchConfig, towel: Template) -> None:
    xy = flat(towel)
    moved = xy.copy()
    moved[7] += [0.0, 0.12]
    cfg = replace(config, ordering="gain", robust_alignment=True, pair_placement=True)
    d = decide(analysis_of(cfg, moved, towel.relevant), {"none": towel}, cfg, np.random.default_rng(0), BOUNDS)
    assert d.partner >= 0 and d.partner_lift_m == 0.0 and "holds" in d.reason  # slid over the table, not lifted
    with pytest.raises(CommandRefused, match="partner"):
        check_command(replace(d, partner_place_xyz=np.array([np.nan, 0.0, 0.0])), cfg)
    with pytest.raises(CommandRefused, match="partner pull"):
        too_far = np.asarray(d.partner_pick_xyz) + [cfg.max_pull_m + 0.1, 0.0, 0.0]
        check_command(replace(d, partner_place_xyz=too_far), cfg)


def test_an_anchor_holds_the_garment_when_both_hands_would_pull_the_same_way(config: StretchConfig,
                                                                            towel: Template) -> None:  # fmt: skip
    xy = flat(towel, 0.0, (0.0, 0.0))
    moved = xy.copy()
    moved[[0, 1]] += [0.0, -0.1]  # both collar corners folded 10 cm towards the hem: both pull up
    cfg = replace(config, ordering="gain", robust_alignment=True, pair_placement=True)
    both = decide(analysis_of(cfg, moved, towel.relevant), {"none": towel}, cfg, np.random.default_rng(0), BOUNDS)
    edges = ({0, 1}, {6, 7})  # the towel is 10 cm short: the alignment fits one edge and pulls the other's corners
    edge = next(e for e in edges if both.landmark in e)
    assert both.partner in edge and both.partner != both.landmark and both.partner_lift_m > 0
    anchored = replace(cfg, pair_anchor_deg=45.0)
    d = decide(analysis_of(anchored, moved, towel.relevant), {"none": towel}, anchored, np.random.default_rng(0),
               BOUNDS)  # fmt: skip
    assert d.landmark == both.landmark and d.partner not in edge  # a corner of the other edge, behind the pull
    assert d.partner_lift_m == 0.0 and "holds" in d.reason
    assert d.partner_pick_xyz is not None and d.partner_place_xyz is not None
    assert np.allclose(d.partner_place_xyz, d.partner_pick_xyz)  # held still
    check_command(d, anchored)
    # pulls that are not parallel keep the worst partner
    apart = xy.copy()
    apart[0] += [-0.1, 0.0]
    apart[7] += [0.1, 0.0]
    d2 = decide(analysis_of(anchored, apart, towel.relevant), {"none": towel}, anchored, np.random.default_rng(0),
                BOUNDS)  # fmt: skip
    assert {d2.landmark, d2.partner} == {0, 7} and d2.partner_lift_m > 0


def test_recentre_only_when_a_needed_target_is_out_of_reach(config: StretchConfig, towel: Template) -> None:
    xy = flat(towel, 0.0, (0.34, 0.0))  # the right corners at x = 0.59, past the workspace less its margin
    cfg = replace(config, ordering="gain", robust_alignment=True, recentre=True)
    near = xy.copy()
    near[6] += [0.0, -0.05]  # the left hem misplaced, its target well inside
    d = decide(analysis_of(cfg, near, towel.relevant), {"none": towel}, cfg, np.random.default_rng(0), BOUNDS)
    assert d.mode == "recentre"
    blocked_only = replace(cfg, recentre_blocked_only=True)
    d = decide(analysis_of(blocked_only, near, towel.relevant), {"none": towel}, blocked_only,
               np.random.default_rng(0), BOUNDS)  # fmt: skip
    assert d.mode == "place" and d.landmark == 6
    far = xy.copy()
    far[7] += [0.0, -0.05]  # the right hem misplaced: its target lies past the edge
    d = decide(analysis_of(blocked_only, far, towel.relevant), {"none": towel}, blocked_only,
               np.random.default_rng(0), BOUNDS)  # fmt: skip
    assert d.mode == "recentre"


def test_a_hidden_landmark_whose_target_is_out_of_reach_blocks_when_counted(config: StretchConfig,
                                                                           towel: Template) -> None:
    xy = flat(towel, 0.0, (0.34, 0.0))  # the right corners' targets lie past the workspace less its margin
    xy[6] += [0.0, -0.05]  # the left hem misplaced, its target well inside
    hidden = towel.relevant.copy()
    hidden[7] = False  # the right hem under a fold: uncertain
    cfg = replace(config, ordering="gain", robust_alignment=True, recentre=True, recentre_blocked_only=True)
    d = decide(analysis_of(cfg, xy, hidden), {"none": towel}, cfg, np.random.default_rng(0), BOUNDS)
    assert d.mode == "place" and d.landmark == 6
    counted = replace(cfg, recentre_counts_hidden=True)
    d = decide(analysis_of(counted, xy, hidden), {"none": towel}, counted, np.random.default_rng(0), BOUNDS)
    assert d.mode == "recentre"


def test_sticky_alignment_keeps_the_last_steps_reading_on_a_tie(config: StretchConfig) -> None:
    # A skirt folded at the waist, flap laid over: the waist pair and the hem pair each fit the template on their
    # own. Without a preference the tie goes by a sum of distances that changes from step to step; with
    # ``sticky_alignment`` the last step's set is kept, and with it where the targets are.
    skirt = load_templates()["Skirt"]
    xy = flat(skirt, 0.0, (0.0, 0.0))
    hems, waist = np.zeros(8, bool), np.zeros(8, bool)
    hems[[6, 7]], waist[[4, 5]] = True, True
    xy[hems] += [0.0, 0.25]
    cfg = replace(config, ordering="gain", robust_alignment=True, sticky_alignment=True)
    for want in (hems, waist):
        d = decide(analysis_of(cfg, xy, skirt.relevant, "Skirt"), {"Skirt": skirt}, cfg, np.random.default_rng(0),
                   BOUNDS, prefer_fitted=want)  # fmt: skip
        assert d.fitted is not None and np.array_equal(d.fitted, want)
        assert np.abs(d.aligned_m[want] - xy[want]).max() < 1e-9
    off = replace(cfg, sticky_alignment=False)
    first = decide(analysis_of(off, xy, skirt.relevant, "Skirt"), {"Skirt": skirt}, off, np.random.default_rng(0),
                   BOUNDS, prefer_fitted=hems)  # fmt: skip
    other = decide(analysis_of(off, xy, skirt.relevant, "Skirt"), {"Skirt": skirt}, off, np.random.default_rng(0),
                   BOUNDS, prefer_fitted=waist)  # fmt: skip
    assert first.fitted is not None and np.array_equal(first.fitted, other.fitted)  # ignored when off


def test_hold_nearest_holds_the_cloth_the_pull_drags(config: StretchConfig, towel: Template) -> None:
    xy = flat(towel, 0.0, (0.0, 0.0))
    xy[7] += [0.0, 0.12]  # right_hem folded up: the only landmark to place
    xy[0] += [0.006, 0.0]  # the diagonal corner is in place but has the largest of the small errors
    cfg = replace(config, ordering="gain", robust_alignment=True, pair_placement=True)
    d = decide(analysis_of(cfg, xy, towel.relevant), {"none": towel}, cfg, np.random.default_rng(0), BOUNDS)
    assert d.landmark == 7 and d.partner == 0 and d.partner_lift_m == 0.0  # held: the largest error
    others = np.array([0, 1, 6])
    nearest = int(others[np.argmin(np.linalg.norm(xy[others] - xy[7], axis=1))])
    near = replace(cfg, pair_hold_nearest=True)
    d = decide(analysis_of(near, xy, towel.relevant), {"none": towel}, near, np.random.default_rng(0), BOUNDS)
    assert d.landmark == 7 and d.partner == nearest != 0 and d.partner_lift_m == 0.0
    assert d.partner_pick_xyz is not None and np.allclose(d.partner_pick_xyz[:2], xy[nearest])
    xy[6] += [0.0, 0.06]  # another landmark needs placing: it is taken along, whatever is nearest
    d = decide(analysis_of(near, xy, towel.relevant), {"none": towel}, near, np.random.default_rng(0), BOUNDS)
    assert d.partner in (6, 7) and d.partner != d.landmark and d.partner_lift_m > 0


def test_a_directed_pull_cut_short_by_the_edge_gives_way_to_a_random_one(config: StretchConfig,
                                                                         towel: Template) -> None:
    xy = flat(towel, 0.0, (0.0, 0.0))
    top = float(np.nanmax(xy[:, 1]))
    xy[:, 1] += 0.6 - config.edge_margin_m - top - 0.005  # the far (top) side 5 mm short of the edge less its margin
    certain = towel.relevant.copy()
    certain[[6, 7]] = False  # the hem hidden: the directed pull would drag the top side further up
    a = analysis_of(config, xy, certain)
    cut = decide(a, {"none": towel}, replace(config, stretch="directed"), np.random.default_rng(0), BOUNDS)
    assert cut.mode == "stretch" and cut.reason.startswith("directed stretching (kept inside the workspace")
    share = replace(config, stretch="directed", directed_min_share=0.5)
    d = decide(a, {"none": towel}, share, np.random.default_rng(0), BOUNDS)
    assert d.mode == "stretch" and d.reason.startswith("random stretching")
    assert "no room for a directed pull" in d.reason
    assert np.linalg.norm(d.place_xyz[:2] - d.pick_xyz[:2]) >= config.min_pull_m  # type: ignore[index]
    with pytest.raises(ValueError, match="directed_min_share"):
        replace(config, directed_min_share=1.5)


def test_a_garment_within_tolerance_that_placement_cannot_improve_settles(config: StretchConfig,
                                                                          towel: Template) -> None:
    xy = flat(towel)
    xy[7] += [0.0, 0.04]  # 2.1 cm off the fit to all four: beyond the placement tolerance (2 cm), inside 3 cm
    cfg = replace(config, ordering="gain", robust_alignment=True, skip_failed_placements=True)
    a, rng = analysis_of(cfg, xy, towel.relevant), np.random.default_rng(0)
    assert decide(a, {"none": towel}, cfg, rng, BOUNDS, skip=frozenset({7})).mode == "stretch"  # option off
    settle = replace(cfg, settle_within_tolerance=True)
    d = decide(a, {"none": towel}, settle, rng, BOUNDS, skip=frozenset({7}))
    assert d.mode == "success" and d.pick_xyz is None and "within tolerance" in d.reason
    assert decide(a, {"none": towel}, settle, rng, BOUNDS).mode == "place"  # its placement is tried first
    xy[7] += [0.0, 0.03]  # 7 cm: out of tolerance under the least-squares fit too
    far = analysis_of(cfg, xy, towel.relevant)
    assert decide(far, {"none": towel}, settle, rng, BOUNDS, skip=frozenset({7})).mode == "stretch"
    hidden = towel.relevant.copy()
    hidden[6] = False  # a hidden landmark: never settled
    xy[7] -= [0.0, 0.03]
    unsure = analysis_of(cfg, xy, hidden)
    assert decide(unsure, {"none": towel}, settle, rng, BOUNDS, skip=frozenset({7})).mode != "success"
