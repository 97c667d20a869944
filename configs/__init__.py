"""Hydra configs, installed as ``cml.configs``.

Importing the package (Hydra does, to read ``pkg://cml.configs``) registers the resolver ``${cml.shared_data:}``,
the shared datasets folder of :func:`cml.paths.shared_data_root` (``$CML_SHARED_DATA`` or the folder beside the
checkout), so no config depends on the directory a command runs in, and ``${cml.shipped_model:}``, the checkpoint of
the CPU model the project ships (:func:`cml.paths.shipped_model`).
"""

from omegaconf import OmegaConf

from cml.paths import shared_data_root, shipped_model

OmegaConf.register_new_resolver("cml.shared_data", lambda: str(shared_data_root()), replace=True)
OmegaConf.register_new_resolver("cml.shipped_model", lambda: str(shipped_model()), replace=True)
