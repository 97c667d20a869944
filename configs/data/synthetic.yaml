# Synthetic garments rendered by cml-synth (In-Lab CSV layout, image-left convention stated in manifest.json).
format: inlab
root: ${paths.data_dir}/synthetic
left_right: image
train_split: train
val_split: val
test_split: test
heatmap_size: ${model.input_size}
sigma: 3.0
bbox_enlarge: 1.1
on_error: skip
swap_if_better: false
cross_dataset: false
