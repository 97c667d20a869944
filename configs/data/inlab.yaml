# In-Lab robot images (info.csv + images/ under root).
format: inlab
root: ${paths.shared_data}/inlab-dev
missing_hint: "the shared datasets folder is paths.shared_data=${paths.shared_data}: set CML_SHARED_DATA=/path/to/datasets or pass paths.shared_data=/path/to/datasets (or data.root=/path/to/inlab-dev)"
left_right: wearer      # the published set labels the wearer's left; swapped to our image-left while reading
train_split: null
val_split: val
test_split: val
heatmap_size: null      # heatmap side px; null: the model's input_size / heatmap_stride
sigma: 6.0              # heatmap Gaussian sigma in input pixels (1.5 heatmap px at stride 4)
bbox_enlarge: 1.1
on_error: skip
swap_if_better: true    # score both left/right orders per image, keep the lower (the original evaluation)
cross_dataset: true     # category top-k with logits masked to the categories this set can map to
# k-fold runs and subsets: image file names to keep (null = all) and to leave out
include: null
exclude: null
