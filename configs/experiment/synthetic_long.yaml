# @package _global_
# The shipped CPU model: the CPU-size network trained for as long as it needs on rendered garments (cml-synth,
# geometric mode), with the sim2real augmentation. Rotations within +-30 deg (p 0.9): garments in the robot scenes
# hang from grippers or lie as the robot laid them, so a small network spends no capacity on upside-down ones (and
# the demo measured +-30 deg to train where +-180 deg did not in CPU minutes).
# Resumable: run it again with resume=auto and the same out_dir.
defaults:
  - override /model: small
  - override /data: synthetic
  - override /augment: sim2real
task_name: synthetic_long
augment:
  rotation: {limit_deg: 30.0, p: 0.9}
optim:
  optimizer:
    lr: 1.0e-3
  scheduler:
    step_size: 40
    gamma: 0.7
train:
  batch_size: 16
  num_workers: 1
  stages: [landmarks, whole]
  stage_epochs: {landmarks: 200, whole: 40}
  early_stopping_patience: 40
  max_time_s: 3300
  checkpoint_every_steps: 200
  log_every_steps: 20
