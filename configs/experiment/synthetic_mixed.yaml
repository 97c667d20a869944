# @package _global_
# The shipped CPU model's last step (docs/model_card.md): one model for the real robot scenes and the simulator's.
# The realistic renderings (In-Lab: sewn garments hanging from two drawn arms; CTU: spread or folded on wooden boards)
# together with geometric ones (plain and patterned cloth folded along the named fold lines or at random, seen from
# above and obliquely: the garment world the stretching policy runs in, and the demo's renderings), fine-tuned from
# the model shipped before (trained on the realistic set alone: it scores about the mean shape on geometric
# renderings), everything at once (stage `all`), 78 % of the training samples realistic. With 58 % realistic (1500
# geometric renderings, seed 305) the realistic error rose by about 6 % and that model was not shipped; this one was,
# by a rule fixed before it was trained (paired non-inferiority on fresh realistic renderings, better on fresh
# geometric ones; issue 10's note of 2026-12-20). The model shipped now is the same recipe from the same start on
# the realistic set rendered again by generator 1.2 (CTU-scene images upright within +-0.8 rad, not turned at
# random), kept by a rule fixed before it was trained (rule 9 in issue 10's note of 2026-12-20, second session).
# Render both sets first (the sets of the shipped run):
#   cml-synth data/realistic --mode realistic --count 2100 --seed 304 --size 400 300
#   cml-synth data/geometric --mode geometric --count 600 --seed 309 --size 400 300 \
#       --garments tee long_sleeve tank shorts trousers skirt towel
# init_checkpoint is the shipped file: to redo the shipped run, start from the model it started from
# (git show 3ee7338:cml/models/weights/cml_small_synthetic.pt > before.pt; init_checkpoint=before.pt).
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
