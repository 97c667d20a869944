"""Procedural cloth and scene textures, and the camera effects of the realistic synthetic images."""

from __future__ import annotations

import numpy as np
import pytest

from cml.robot.sim.materials import (
    CLOTHS,
    Cloth,
    camera_effects,
    cloth_texture,
    sample_cloth,
    wall_texture,
    wood_texture,
)


def test_each_cloth_is_deterministic_and_looks_like_its_kind() -> None:
    textures = {}
    for kind in CLOTHS:
        cloth = Cloth(kind=kind, rgb=(0.1, 0.13, 0.3), rgb2=(0.92, 0.92, 0.9), scale=8.0, seed=3)
        tex = cloth_texture(cloth, size=128)
        assert tex.shape == (128, 128, 3) and tex.dtype == np.uint8
        np.testing.assert_array_equal(tex, cloth_texture(cloth, size=128))
        textures[kind] = tex.astype(np.float64)
    # Plain jersey stays near its colour; stripes and prints show both colours.
    assert np.abs(textures["jersey"].mean((0, 1)) - np.array([0.1, 0.13, 0.3]) * 255).max() < 20
    for kind in ("stripes", "print"):
        grey = textures[kind].mean(2)
        assert grey.max() - grey.min() > 120, kind
    # Stripes run across the garment: rows are uniform, columns are not.
    grey = textures["stripes"].mean(2)
    assert grey.std(axis=1).mean() < 0.3 * grey.std(axis=0).mean()


def test_sampled_cloths_cover_the_kinds_and_denim_is_blue() -> None:
    rng = np.random.default_rng(0)
    cloths = [sample_cloth(rng) for _ in range(300)]
    assert {c.kind for c in cloths} == set(CLOTHS)
    for c in cloths:
        if c.kind == "denim":
            assert c.rgb[2] > c.rgb[0] and c.rgb[2] > c.rgb[1]
    with pytest.raises(ValueError, match="unknown cloth"):
        cloth_texture(Cloth(kind="velvet"))


def test_scene_textures_and_camera_effects() -> None:
    rng = np.random.default_rng(1)
    wood = wood_texture(rng, size=128).astype(np.float64)
    assert wood[..., 0].mean() > wood[..., 2].mean() + 5  # brownish boards, never blue or grey
    wall = wall_texture(rng, size=64).astype(np.float64)
    assert wall.std((0, 1)).max() < 15 and wall.mean() > 140  # a plain light wall
    frame = np.full((60, 80, 3), 128, np.uint8)
    noisy, quality = camera_effects(frame, np.random.default_rng(2))
    assert noisy.shape == frame.shape and noisy.dtype == np.uint8 and 60 <= quality <= 95
    assert 0.5 < np.abs(noisy.astype(np.float64) - 128).mean() < 8
    again, _ = camera_effects(frame, np.random.default_rng(2))
    np.testing.assert_array_equal(noisy, again)


def test_chest_graphics_on_plain_tops_only_upright_above_the_middle() -> None:
    rng = np.random.default_rng(4)
    tops = [sample_cloth(rng, upper=True) for _ in range(400)]
    with_graphic = [c for c in tops if c.graphic_seed]
    assert all(c.kind in ("jersey", "knit") for c in with_graphic)
    plain = sum(c.kind in ("jersey", "knit") for c in tops)
    assert 0.2 < len(with_graphic) / plain < 0.4  # GRAPHIC_P of the plain tops
    assert not any(sample_cloth(rng, upper=False).graphic_seed for _ in range(200))
    dark = Cloth(kind="jersey", rgb=(0.08, 0.08, 0.09), seed=1)
    printed = Cloth(kind="jersey", rgb=(0.08, 0.08, 0.09), seed=1, graphic_seed=8)
    bare, tex = cloth_texture(dark, 128).astype(np.float64), cloth_texture(printed, 128).astype(np.float64)
    np.testing.assert_array_equal(tex, cloth_texture(printed, 128))
    changed = np.abs(tex - bare).max(axis=2) > 60  # a light print on dark cloth
    rows, cols = np.nonzero(changed)
    assert changed.mean() > 0.01
    # MuJoCo maps texture row r to v = r / size (row 0 at the hem): the print lies above the middle in v.
    assert rows.min() > 0.3 * 128 and rows.mean() > 0.5 * 128
    assert 0.2 * 128 < cols.mean() < 0.8 * 128
