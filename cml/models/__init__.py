"""cml.models: oriented convolutions, the VGG16 backbone, heads, the assembled network, losses.

``build_model(name, ...)`` builds ``"cml_vgg16_orn"`` (paper), ``"liu_lu_vgg16"`` (plain VGG) or ``"small"``
(CPU-size) networks; see :mod:`cml.models.network`.
"""

from cml.models.losses import LandmarkCategoryLoss
from cml.models.network import IMAGENET_MEAN, IMAGENET_STD, MODEL_CONFIGS, LandmarkCategoryNet, build_model

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "MODEL_CONFIGS",
    "LandmarkCategoryLoss",
    "LandmarkCategoryNet",
    "build_model",
]
