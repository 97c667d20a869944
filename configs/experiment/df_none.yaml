# @package _global_
# Paper run on DeepFashion: the paper network with augmentation "none".
defaults:
  - override /model: cml_vgg16_orn
  - override /data: deepfashion
  - override /augment: none
task_name: df_none
