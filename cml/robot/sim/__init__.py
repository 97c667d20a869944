"""Garment world in MuJoCo: procedural garments, flex-cloth physics, a pick-and-place robot, rendering with
landmark ground truth, and the ``cml-synth`` dataset generator.

Importing this package needs numpy and scipy only; the MuJoCo-backed modules (:mod:`.world`, :mod:`.scene`,
:mod:`.render`, :mod:`.synth`) import ``mujoco`` themselves.
"""

import os

# Offscreen rendering without a display: EGL (Mesa renders on the CPU). Must be set before ``mujoco`` is first
# imported; an explicit MUJOCO_GL from the user wins.
os.environ.setdefault("MUJOCO_GL", "egl")
