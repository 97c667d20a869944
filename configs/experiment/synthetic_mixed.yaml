# @package _global_
# A candidate for the shipped CPU model: one model for the real robot scenes and the simulator's. The realistic
# renderings (In-Lab: sewn garments hanging from two drawn arms; CTU: spread or folded on wooden boards) together
# with the geometric ones (plain and patterned cloth folded along the named fold lines or at random, seen from above
# and obliquely: the garment world the stretching policy runs in, and the demo's renderings), fine-tuned from the
# shipped model, everything at once (stage `all`). The shipped model, trained on the realistic set alone, scores
# about the mean shape on geometric renderings and places about a third of the stretching episodes' landmarks
# within 3 cm. Trained and measured this way (twice), not shipped: on the realistic test split it missed the rule it
# was to be shipped by (docs/model_card.md describes the model that is shipped).
# Render both sets first (the sets of that run):
#   cml-synth data/realistic --mode realistic --count 2100 --seed 304 --size 400 300
#   cml-synth data/geometric --mode geometric --count 1500 --seed 305 --size 400 300 \
#       --garments tee long_sleeve tank shorts trousers skirt towel
# Resumable: run it again with resume=auto and the same out_dir.
defaults:
  - override /model: small
  - override /data: synthetic
  - override /augment: sim2real
task_name: synthetic_mixed
init_checkpoint: ${paths.shipped_model}
data:
  root: ${paths.data_dir}/realistic
  extra_roots: ["${paths.data_dir}/geometric"]
  render: {count: 2100, size: [400, 300], mode: realistic, seed: 304,
           garments: [tee, long_sleeve, tank, shorts, trousers, skirt, towel]}
augment:
  rotation: {limit_deg: 30.0, p: 0.9}
optim:
  optimizer:
    lr: 3.0e-4
  scheduler:
    step_size: 5
    gamma: 0.6
train:
  batch_size: 16
  num_workers: 1
  stages: [all]
  stage_epochs: {all: 14}
  early_stopping_patience: 5
  max_time_s: 3000
  checkpoint_every_steps: 100
  log_every_steps: 20
