# Paper: Adam lr 2e-4, x0.8 every 5 epochs (Adam's state is kept across steps, unlike the original).
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 2.0e-4
  weight_decay: 0.0
scheduler:
  _target_: torch.optim.lr_scheduler.StepLR
  _partial_: true
  step_size: 5
  gamma: 0.8
