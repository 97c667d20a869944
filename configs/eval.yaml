# cml-eval: evaluate a checkpoint or an ONNX file on a configured dataset.
defaults:
  - _self_
  - paths: default
  - model: small          # only used for data sizes when neither checkpoint nor ONNX says (never for weights)
  - data: inlab
  - hydra: default

task_name: eval
seed: 0
checkpoint: null          # path to a cml checkpoint (.pt)
onnx: null                # or path to an exported ONNX model (evaluated with onnxruntime)
name: null                # row name in the tables (default: the file name)
split: ${data.test_split}
out_dir: null             # default outputs/eval/<dataset>[-<split>]/<model>, so evaluations never overwrite each other
batch_size: 16
gallery_size: 12
max_skipped: 0.05         # fail (exit 2) when more than this fraction of the split could not be evaluated
device: auto
flip_test: null           # null: as the checkpoint (config.flip_test) or ONNX model (cml.flip_test) says; true/false
