# @package _global_
# The main job (make demo): the CPU-size network on synthetic garments, bounded wall time.
# A CPU demo has minutes, not the paper's 50 epochs over 200k images, so it departs from the paper's recipe where
# measured to matter (150 s runs of the landmark stage, val NE: lr 2e-4 no augmentation 0.56 -> lr 1e-3 0.32;
# with the paper's +-180 deg rotation 0.56 (no progress yet); +-30 deg 0.35): lr 1e-3 and rotations within +-30 deg.
# Second stage `all` instead of the paper's `whole`: `whole` freezes the landmark branch and moves the backbone by the
# category loss alone, and in the first long CPU run it cost landmark accuracy (validation NE 0.168 -> 0.203, issue
# 10's note of 2026-12-15); `all` trains the category head with the landmark loss still on (commit f7b11f3), as the
# shipped model's run did. Epochs 36 + 14 (was 24 + 10, which finished in 370 s of the 600 s cap on a free CPU, synthetic
# test NE 0.1319 = 0.54 x the mean shape; 36 + 14: 475 s, 0.1259 = 0.51 x; both `make demo`, 2026-12-20).
defaults:
  - override /model: small
  - override /data: synthetic
  - override /augment: rotation_elastic
task_name: demo
augment:
  rotation: {limit_deg: 30.0, p: 0.9}
optim:
  optimizer:
    lr: 1.0e-3
train:
  batch_size: 16
  num_workers: 1
  stages: [landmarks, all]
  stage_epochs: {landmarks: 36, all: 14}
  early_stopping_patience: 8
  max_time_s: 660           # safety cap on the whole training
  # The cap divided as the epochs are: on a slower machine each stage is cut in proportion, instead of the cap cutting
  # the second stage (where the category head trains) short (2026-12-20: 968 steps, `all` cut, top-1 0.375).
  stage_time_share: ${train.stage_epochs}
  log_every_steps: 5
