# @package _global_
# Paper run on DeepFashion: the paper network with augmentation "rotation".
defaults:
  - override /model: cml_vgg16_orn
  - override /data: deepfashion
  - override /augment: rotation
task_name: df_rotation
