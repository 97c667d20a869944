"""The one place for the landmark and category tables shared by every module.

Landmark order (8 slots, DeepFashion convention, image-left/right):
``L.Col, R.Col, L.Slv, R.Slv, L.Wst, R.Wst, L.Hem, R.Hem``.

Categories are the 50 classes of DeepFashion's *Category and Attribute Prediction* benchmark,
indexed 0..49 in the order of ``Anno/list_category_cloth.txt`` (file index minus one).
"""

from __future__ import annotations

from typing import Final

LANDMARK_NAMES: Final[tuple[str, ...]] = (
    "left_collar",
    "right_collar",
    "left_sleeve",
    "right_sleeve",
    "left_waistline",
    "right_waistline",
    "left_hem",
    "right_hem",
)
LANDMARK_SHORT: Final[tuple[str, ...]] = ("L.Col", "R.Col", "L.Slv", "R.Slv", "L.Wst", "R.Wst", "L.Hem", "R.Hem")
#: Short keys used by the In-Lab CSV columns (``lm_<key>_x``).
LANDMARK_KEYS: Final[tuple[str, ...]] = ("lc", "rc", "ls", "rs", "lw", "rw", "lh", "rh")
NUM_LANDMARKS: Final[int] = len(LANDMARK_NAMES)

#: ``FLIP_INDICES[k]`` is the slot that landmark ``k`` moves to under a left/right mirror.
FLIP_INDICES: Final[tuple[int, ...]] = (1, 0, 3, 2, 5, 4, 7, 6)

#: (name, clothes type) with type 1 upper-body, 2 lower-body, 3 full-body, as in list_category_cloth.txt.
DEEPFASHION_CATEGORIES: Final[tuple[tuple[str, int], ...]] = (
    ("Anorak", 1), ("Blazer", 1), ("Blouse", 1), ("Bomber", 1), ("Button-Down", 1),
    ("Cardigan", 1), ("Flannel", 1), ("Halter", 1), ("Henley", 1), ("Hoodie", 1),
    ("Jacket", 1), ("Jersey", 1), ("Parka", 1), ("Peacoat", 1), ("Poncho", 1),
    ("Sweater", 1), ("Tank", 1), ("Tee", 1), ("Top", 1), ("Turtleneck", 1),
    ("Capris", 2), ("Chinos", 2), ("Culottes", 2), ("Cutoffs", 2), ("Gauchos", 2),
    ("Jeans", 2), ("Jeggings", 2), ("Jodhpurs", 2), ("Joggers", 2), ("Leggings", 2),
    ("Sarong", 2), ("Shorts", 2), ("Skirt", 2), ("Sweatpants", 2), ("Sweatshorts", 2),
    ("Trunks", 2), ("Caftan", 3), ("Cape", 3), ("Coat", 3), ("Coverup", 3),
    ("Dress", 3), ("Jumpsuit", 3), ("Kaftan", 3), ("Kimono", 3), ("Nightdress", 3),
    ("Onesie", 3), ("Robe", 3), ("Romper", 3), ("Shirtdress", 3), ("Sundress", 3),
)  # fmt: skip
CATEGORY_NAMES: Final[tuple[str, ...]] = tuple(name for name, _ in DEEPFASHION_CATEGORIES)
NUM_CATEGORIES: Final[int] = len(CATEGORY_NAMES)
CLOTHES_TYPE_UPPER, CLOTHES_TYPE_LOWER, CLOTHES_TYPE_FULL = 1, 2, 3

#: Which of our 8 slots DeepFashion's landmarks fill, per clothes type (list_landmarks.txt order).
#: Upper-body: collar L/R, sleeve L/R, hem L/R.  Lower-body: waistline L/R, hem L/R.
#: Full-body: collar L/R, sleeve L/R, waistline L/R, hem L/R.
DEEPFASHION_LANDMARK_SLOTS: Final[dict[int, tuple[int, ...]]] = {
    CLOTHES_TYPE_UPPER: (0, 1, 2, 3, 6, 7),
    CLOTHES_TYPE_LOWER: (4, 5, 6, 7),
    CLOTHES_TYPE_FULL: (0, 1, 2, 3, 4, 5, 6, 7),
}

#: CTU garment type -> DeepFashion category names it may be (ICARSC 2020 appendix). ``towel`` has none.
CTU_TO_DEEPFASHION: Final[dict[str, tuple[str, ...]]] = {
    "blouse": ("Blouse",),
    "hoody": ("Hoodie", "Sweater"),
    "pants": ("Jeans", "Jeggings", "Joggers", "Leggings"),
    "polo": ("Tee", "Button-Down"),
    "polo-long": ("Button-Down", "Henley", "Jacket"),
    "skirt": ("Skirt",),
    "tshirt": ("Tee",),
    "tshirt-long": ("Cardigan", "Sweater", "Tee"),
    "towel": (),
}

#: Category index used for "no DeepFashion category" (e.g. towels): samples keep ``category = -1``.
NO_CATEGORY: Final[int] = -1


def category_index(name: str) -> int:
    """Return the 0-based DeepFashion-50 index of a category name (case-insensitive).

    Raises:
        KeyError: if the name is not one of the 50 DeepFashion categories.
    """
    lowered = name.strip().lower()
    for i, known in enumerate(CATEGORY_NAMES):
        if known.lower() == lowered:
            return i
    raise KeyError(f"unknown DeepFashion category {name!r}; known: {', '.join(CATEGORY_NAMES)}")


def category_name(index: int) -> str:
    """Return the name of a 0-based category index, ``"none"`` for :data:`NO_CATEGORY`."""
    if index == NO_CATEGORY:
        return "none"
    if not 0 <= index < NUM_CATEGORIES:
        raise KeyError(f"category index {index} outside 0..{NUM_CATEGORIES - 1}")
    return CATEGORY_NAMES[index]


def ctu_categories(ctu_type: str) -> tuple[int, ...]:
    """DeepFashion indices a CTU garment type maps to (empty for towels).

    Raises:
        KeyError: for a type that is not in the CTU dataset.
    """
    key = ctu_type.strip().lower()
    if key not in CTU_TO_DEEPFASHION:
        raise KeyError(f"unknown CTU garment type {ctu_type!r}; known: {', '.join(CTU_TO_DEEPFASHION)}")
    return tuple(category_index(n) for n in CTU_TO_DEEPFASHION[key])


#: Input normalisation of the network (ImageNet statistics, RGB, on images scaled to [0, 1]).
IMAGE_MEAN: Final[tuple[float, float, float]] = (0.485, 0.456, 0.406)
IMAGE_STD: Final[tuple[float, float, float]] = (0.229, 0.224, 0.225)
