# Synthetic garments rendered by cml-synth (In-Lab CSV layout, image-left convention stated in manifest.json).
format: inlab
root: ${paths.data_dir}/synthetic
# When root is missing: the error gives the cml-synth command that renders this set (the demo's 480 garments,
# about 2 minutes on 2 cores); cml-train data.render_if_missing=true runs it.
render: {count: 480, size: [256, 192], mode: geometric, seed: 0, garments: [tee, long_sleeve, tank, shorts, trousers, skirt]}
render_if_missing: false
extra_roots: []         # more cml-synth folders read after root (each with its own splits), e.g. another scene
left_right: image
train_split: train
val_split: val
test_split: test
heatmap_size: null      # heatmap side px; null: the model's input_size / heatmap_stride
sigma: 6.0              # heatmap Gaussian sigma in input pixels (1.5 heatmap px at stride 4)
bbox_enlarge: 1.1
on_error: skip
swap_if_better: false
cross_dataset: false
# k-fold runs and subsets: image file names to keep (null = all) and to leave out
include: null
exclude: null
