# @package _global_
# Paper run on DeepFashion: the paper network with augmentation "rotation_elastic".
defaults:
  - override /model: cml_vgg16_orn
  - override /data: deepfashion
  - override /augment: rotation_elastic
task_name: df_rotation_elastic
