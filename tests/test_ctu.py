"""CTU YAML reader on the 3 real annotations, and its typo tolerance and errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cml.data.ctu import normalise_node_name, read_ctu, read_ctu_folder
from cml.data.errors import DataError
from cml.data.schema import load_sample
from cml.data.tables import CATEGORY_NAMES

pytestmark = pytest.mark.data


def test_three_real_annotations_parse(ctu_root: Path) -> None:
    anns = read_ctu_folder(ctu_root)
    assert [a.image_path.name for a in anns] == ["cloC00023.png", "cloC01158.png", "cloC02321.png"]
    pants, polo, folded = anns
    assert pants.meta["ctu_type"] == "pants" and pants.category_name == "Jeans"
    assert [CATEGORY_NAMES[i] for i in pants.meta["categories"]] == ["Jeans", "Jeggings", "Joggers", "Leggings"]
    assert polo.category_name == "Tee" and polo.meta["shape"] == "wrinkled" and len(polo.meta["moves"]) == 4
    np.testing.assert_array_equal(pants.visible, [0, 0, 0, 0, 1, 1, 1, 1])
    np.testing.assert_array_equal(polo.visible, [1, 1, 1, 1, 0, 0, 1, 1])
    for a in anns:
        s = load_sample(a)
        assert s.image.shape == (1024, 1280, 3)
        assert s.depth is not None and s.depth.shape == (480, 640) and s.depth.dtype == np.float32
        valid = s.depth[s.depth > 0]
        assert 0.5 < np.median(valid) < 1.5  # metres, not millimetres
        poly = np.array([(x, y) for _, x, y in a.meta["polygon"]])
        np.testing.assert_allclose(s.bbox, [*poly.min(0), *poly.max(0)], rtol=1e-6)
    assert len(folded.meta["fold_lines"]) == 2 and pants.meta["fold_lines"] == []


def test_corner_mapping_and_wearer_convention(ctu_root: Path) -> None:
    image = read_ctu(ctu_root / "cloA01158.yaml", left_right="image")
    poly = {n: np.array([x, y]) for n, x, y in image.meta["polygon"]}
    # typos in the file (collar-rigth, left-sleave-outer) are fixed before matching
    assert "collar-right" in poly and "left-sleeve-outer" in poly
    # in the file's own (wearer's) convention: collar from the neckline, sleeve = midpoint of its two corners
    np.testing.assert_allclose(image.landmarks[0], poly["neckline-left"])
    np.testing.assert_allclose(image.landmarks[2], (poly["left-sleeve-inner"] + poly["left-sleeve-outer"]) / 2)
    np.testing.assert_allclose(image.landmarks[6], poly["bottom-left"])
    wearer = read_ctu(ctu_root / "cloA01158.yaml")  # default: swap the wearer's left to our image-left
    np.testing.assert_allclose(wearer.landmarks[1], poly["neckline-left"])
    pants = read_ctu(ctu_root / "cloA00023.yaml", left_right="image")
    pp = {n: np.array([x, y]) for n, x, y in pants.meta["polygon"]}
    np.testing.assert_allclose(pants.landmarks[4], pp["top-left"])
    np.testing.assert_allclose(pants.landmarks[7], (pp["right-leg-outer"] + pp["right-leg-inner"]) / 2)


def test_typo_normalisation() -> None:
    assert normalise_node_name("collar-rigth") == "collar-right"
    assert normalise_node_name("Right_Sleave Inner") == "right-sleeve-inner"
    assert normalise_node_name("fold_1") == "fold-1"


def test_bad_yaml_is_a_clear_error(tmp_path: Path) -> None:
    p = tmp_path / "cloA9.yaml"
    p.write_text("type: pants\nnode_names:\n- [top-left]\npoly_c:\n- [1, 2]\n- [3, 4]\npath_c: x.png\n")
    with pytest.raises(DataError, match="cloA9.yaml: 1 node_names but 2 poly_c points"):
        read_ctu(p)
    p.write_text("type: socks\nnode_names: []\npoly_c: []\npath_c: x.png\n")
    with pytest.raises(DataError, match="unknown CTU garment type 'socks'"):
        read_ctu(p)
    p.write_text("type: [unclosed\n")
    with pytest.raises(DataError, match="not valid YAML"):
        read_ctu(p)
