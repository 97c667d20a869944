# @package _global_
# The main job (make demo): the CPU-size network on synthetic garments, bounded wall time.
defaults:
  - override /model: small
  - override /data: synthetic
  - override /augment: rotation_elastic
task_name: demo
train:
  batch_size: 16
  num_workers: 1
  stages: [landmarks, whole]
  max_epochs: 14            # per stage: both stages fit the time cap on a 2-core CPU
  early_stopping_patience: 5
  max_time_s: 600           # safety cap on the whole training
  log_every_steps: 5
