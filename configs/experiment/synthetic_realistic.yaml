# @package _global_
# The shipped CPU model, second generation: the shipped synthetic model fine-tuned on the realistic renderings
# (cml-synth --mode realistic: sewn two-layer garments of procedural cloth hanging from two drawn robot arms in a lab,
# or spread, wrinkled and folded on wooden boards seen from above), everything at once (stage `all`), so the category
# head trains while the landmarks keep their supervision (the paper's `whole` stage moved the backbone under the
# frozen landmark branch and cost landmark accuracy in the first long run).
# Render the data first (benchmarks/bench_sim.py --realistic N prints its rate):
#   cml-synth data/realistic --mode realistic --count 2500 --seed 303 --size 400 300
# Resumable: run it again with resume=auto and the same out_dir.
defaults:
  - override /model: small
  - override /data: synthetic
  - override /augment: sim2real
task_name: synthetic_realistic
init_checkpoint: ${paths.shipped_model}
data:
  root: ${paths.data_dir}/realistic
  render: {count: 2500, size: [400, 300], mode: realistic, seed: 303,
           garments: [tee, long_sleeve, tank, shorts, trousers, skirt, towel]}
augment:
  rotation: {limit_deg: 30.0, p: 0.9}
optim:
  optimizer:
    lr: 5.0e-4
  scheduler:
    step_size: 6
    gamma: 0.6
train:
  batch_size: 16
  num_workers: 1
  stages: [all]
  stage_epochs: {all: 20}
  early_stopping_patience: 6
  max_time_s: 2700
  checkpoint_every_steps: 100
  log_every_steps: 20
