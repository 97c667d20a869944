from cml.data import tables


def test_flip_indices_are_an_involution_swapping_left_and_right() -> None:
    flip = tables.FLIP_INDICES
    assert sorted(flip) == list(range(tables.NUM_LANDMARKS))
    for i, j in enumerate(flip):
        assert flip[j] == i
        assert tables.LANDMARK_NAMES[i].replace("left", "right") == tables.LANDMARK_NAMES[j] or tables.LANDMARK_NAMES[
            i
        ].replace("right", "left") == tables.LANDMARK_NAMES[j]


def test_category_table_matches_the_published_indices() -> None:
    # 0-based indices used by the In-Lab CSV (category_label column).
    assert tables.NUM_CATEGORIES == 50
    assert tables.category_index("Tee") == 17
    assert tables.category_index("sweater") == 15
    assert tables.category_index("Tank") == 16
    assert tables.category_index("Jacket") == 10
    assert tables.category_index("Jeans") == 25


def test_ctu_mapping() -> None:
    assert [tables.CATEGORY_NAMES[i] for i in tables.ctu_categories("pants")] == [
        "Jeans", "Jeggings", "Joggers", "Leggings"
    ]  # fmt: skip
    assert tables.ctu_categories("towel") == ()
    assert [tables.CATEGORY_NAMES[i] for i in tables.ctu_categories("polo-long")] == ["Button-Down", "Henley", "Jacket"]
    try:
        tables.ctu_categories("sock")
    except KeyError as e:
        assert "sock" in str(e)
    else:
        raise AssertionError("unknown CTU type accepted")
