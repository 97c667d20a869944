"""Hydra configs, installed as ``cml.configs``."""
