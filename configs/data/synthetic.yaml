# Synthetic garments rendered by cml-synth (In-Lab CSV layout, image-left convention stated in manifest.json).
format: inlab
root: ${paths.data_dir}/synthetic
# When root is missing: the error gives the cml-synth command that renders this set (the demo's 480 garments,
# about 2 minutes on 2 cores); cml-train data.render_if_missing=true runs it.
render: {count: 480, size: [256, 192], mode: geometric, seed: 0, garments: [tee, long_sleeve, tank, shorts, trousers, skirt]}
render_if_missing: false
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
