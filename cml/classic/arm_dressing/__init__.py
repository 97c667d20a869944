"""Arm dressing with waypoint planning, speed and workspace safety, failure detection, re-planning and voice commands
(classic baseline after Chance et al., "An Assistive Robot to Support Dressing - Strategies for Planning and Error
Handling").

- :mod:`.planner`: waypoints from the shoulder, elbow and wrist (the paper's eqs. 6-15), orientations as
  quaternions, refusals of bad joints and unreachable poses;
- :mod:`.speed`: the speed law by distance to the user (its continuity choice documented there);
- :mod:`.workspace`: the interactive workspace, spheres around the path;
- :mod:`.detectors`: confidence-band failure detectors (gyroscope, accelerometer, force);
- :mod:`.replan`: re-planning after the arm moved or the garment snagged;
- :mod:`.hri`: the voice vocabulary and its corrections in the user's frame; :mod:`.speech`: recognition
  (pocketsphinx) and the voice (espeak-ng);
- :mod:`.scene` and :mod:`.sim`: the simulated dressing (mannequin arm, sleeve tube, compliant gripper with an
  IMU); :mod:`.evaluate`: ``cml-eval-arm-dressing``.

The planning, speed, workspace, detector and re-planning modules are plain numpy; only :mod:`.scene`,
:mod:`.sim` and :mod:`.evaluate` import MuJoCo, and only :mod:`.speech` the speech packages.
"""
