# Primary config of cml-train / cml-eval. Pick one of each group; experiments patch on top.
defaults:
  - _self_
  - paths: default
  - model: small
  - data: synthetic
  - augment: rotation_elastic
  - optim: adam
  - hydra: default
  - experiment: null

task_name: train
seed: 0
# Where this run writes checkpoints, TensorBoard events, metrics.json and reports (the Hydra run directory by
# default; cml-train puts Hydra's own files in the same folder when out_dir is given).
out_dir: ${hydra:runtime.output_dir}
device: auto            # auto | cpu | cuda | cuda:N
deterministic: true     # torch.use_deterministic_algorithms; bitwise-reproducible on CPU
amp: true               # mixed precision (bf16/fp16 autocast) on GPU only; ignored on CPU
init_checkpoint: null   # fine-tuning: start from these weights (a checkpoint .pt; not its optimizer or position); the run
                        # records the file it started from (path, sha256, weights fingerprint) in out_dir/init.json
resume: null            # null | auto (newest loadable checkpoint under out_dir/checkpoints) | path/to/checkpoint.pt
# Test-time flip: validation, cml-eval, the ONNX export and the robot runner average the network's outputs on a crop
# and on its mirror image (left/right landmarks swapped back); saved with every checkpoint, so all of them follow it.
flip_test: true

train:
  batch_size: 32
  num_workers: 2
  # Paper schedule: the landmark branch first, then the whole network with the landmark branch frozen.
  stages: [landmarks, whole]
  max_epochs: 50          # per stage
  stage_epochs: null      # optional per-stage override, e.g. {landmarks: 25, whole: 10}
  early_stopping_patience: 5   # epochs without val improvement (per stage); 0 = off
  max_steps: null         # stop after this many optimizer steps in total (tests, smoke runs)
  max_time_s: null        # stop cleanly (with a checkpoint) after this wall time
  stage_time_share: null  # with max_time_s, e.g. {landmarks: 36, all: 14}: a stage ends at the first epoch end past
                          # its share of the cap (cumulative from the start; the last stage has the rest)
  checkpoint_every_steps: 0    # also write last.pt mid-epoch every N steps (0 = only at epoch ends)
  keep_epochs: 2          # epoch_NNN.pt files kept besides last/best/best_<stage> (newest first; null = all)
  log_every_steps: 10
  grad_clip_norm: null
  val_images: 8           # validation images drawn into TensorBoard each epoch
  sync_batchnorm: true    # under DDP on GPU; SyncBatchNorm does not run on CPU, where statistics stay per rank
  dump_grads: null        # path: save the first step's gradients (DDP/one-process parity checks)

loss:
  _target_: cml.models.losses.LandmarkCategoryLoss
  category_weight: 1.0
  attribute_weight: 20.0
  # KL of the spatial softmax (O(0.1-1) once trained; Liu & Lu's MSE of heatmap_output=gaussian took weight 10)
  heatmap_weight: 1.0
  attribute_class_weights: [0.1, 1.0]
  heatmap_loss: ${model.heatmap_output}
