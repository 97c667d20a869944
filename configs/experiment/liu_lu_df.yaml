# @package _global_
# Liu & Lu baseline on DeepFashion (plain VGG16), no rotation or elastic augmentation.
defaults:
  - override /model: liu_lu_vgg16
  - override /data: deepfashion
  - override /augment: none
task_name: liu_lu_df
