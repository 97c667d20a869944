"""The stretching manipulation framework: flatten a garment by moving its landmarks to where its category's template
says they belong (analysis step, landmark placement or stochastic stretching, stop rules), scored closed-loop.

Modules: :mod:`.config` (the policy's settings), :mod:`.templates` (per-category landmark layouts and their rigid
alignment), :mod:`.analysis` (virtual top-down view, contour, perception, table-plane landmarks and uncertainties),
:mod:`.oracle` (perception from the simulator's true landmarks), :mod:`.policy` (the decision of one step),
:mod:`.episode` (the closed loop on any :class:`cml.robot.interface.Robot`, its log and GIF). Numpy, OpenCV and
onnxruntime only; :mod:`.evaluate` and :mod:`.cli` build simulated worlds and so import :mod:`cml.robot.sim`.
"""
