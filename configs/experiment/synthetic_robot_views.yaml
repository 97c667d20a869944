# @package _global_
# The shipped model fine-tuned on what the stretching policy shows it as well: the garment's box in the virtual top
# view of the episodes' garment world (cml-synth-views: the grid's states, flaps over and under, crumbled, flat, after
# 0-3 random pulls, half of them in the episodes' look), beside the two sets the shipped model was trained on (the
# realistic In-Lab / CTU renderings and the geometric ones), everything at once (stage `all`). Three runs, each under a
# rule fixed before it trained (docs/stretching.md, "Training on the policy's own view"): 21, this file as it is;
# 22, 10 more epochs from 21's best.pt (init_checkpoint=<21>/checkpoints/best.pt "train.stage_epochs={all: 10}"
# optim.scheduler.step_size=3 train.early_stopping_patience=4 train.max_time_s=1500); 23, 8 more epochs from 22's
# best.pt with a second views set (extra_roots + data/views501, "train.stage_epochs={all: 8}"
# optim.scheduler.step_size=3 train.early_stopping_patience=4 train.max_time_s=2400). 21 and 22 were not shipped; 23
# passed its rule and is the shipped model (docs/model_card.md gives the whole chain).
# Render the sets first:
#   cml-synth data/realistic --mode realistic --count 2100 --seed 304 --size 400 300
#   cml-synth data/geometric --mode geometric --count 600 --seed 309 --size 400 300 \
#       --garments tee long_sleeve tank shorts trousers skirt towel
#   cml-synth-views data/views --count 1600 --seed 500
#   cml-synth-views data/views501 --count 1600 --seed 501      (rule 23 only)
# Resumable: run it again with resume=auto and the same out_dir.
defaults:
  - override /model: small
  - override /data: synthetic
  - override /augment: sim2real
task_name: synthetic_robot_views
init_checkpoint: ${paths.shipped_model}
data:
  root: ${paths.data_dir}/realistic
  extra_roots: ["${paths.data_dir}/geometric", "${paths.data_dir}/views"]
  render: {count: 2100, size: [400, 300], mode: realistic, seed: 304,
           garments: [tee, long_sleeve, tank, shorts, trousers, skirt, towel]}
augment:
  rotation: {limit_deg: 30.0, p: 0.9}
optim:
  optimizer:
    lr: 3.0e-4
  scheduler:
    step_size: 2
    gamma: 0.6
train:
  batch_size: 16
  num_workers: 1
  stages: [all]
  stage_epochs: {all: 6}
  early_stopping_patience: 3
  max_time_s: 2100
  checkpoint_every_steps: 100
  log_every_steps: 20
