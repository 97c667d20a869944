# @package _global_
# Few-shot adaptation to a user's robot scene: fine-tune a synthetic-trained checkpoint on a few dozen labelled
# CTU images (cml-train experiment=ctu_finetune init_checkpoint=...). cml-eval-kfold runs it k times, each fold
# left out, and scores the held-out images. Gentle augmentation (the scene is fixed: garments lie on a table), a lower
# learning rate than from scratch, a fixed step budget (no early stopping: there is no separate validation set).
defaults:
  - override /model: small
  - override /data: ctu
  - override /augment: sim2real
task_name: ctu_finetune
init_checkpoint: ${paths.shipped_model}
augment:
  rotation: {limit_deg: 180.0, p: 0.9}
data:
  train_split: null
  val_split: null
optim:
  optimizer:
    lr: 3.0e-4
  scheduler:
    step_size: 30
    gamma: 0.5
train:
  batch_size: 8
  num_workers: 0
  stages: [landmarks, whole]
  stage_epochs: {landmarks: 40, whole: 10}
  early_stopping_patience: 0
  keep_epochs: 0
  val_images: 4
  log_every_steps: 5
kfold:
  k: 3
  seed: 0
