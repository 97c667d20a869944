# @package _global_
# Paper run on DeepFashion: the paper network with augmentation "elastic".
defaults:
  - override /model: cml_vgg16_orn
  - override /data: deepfashion
  - override /augment: elastic
task_name: df_elastic
