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
  max_epochs: 30
  early_stopping_patience: 5
  max_time_s: 600
  log_every_steps: 5
