# @package _global_
# Fine-tune on CTU garments with the paper's best elastic setting.
defaults:
  - override /model: cml_vgg16_orn
  - override /data: ctu
  - override /augment: rotation_elastic
task_name: ctu_train
train:
  batch_size: 16
