# DeepFashion Category and Attribute Prediction benchmark (Anno/, Eval/, img/ under root).
format: deepfashion
root: ${paths.shared_data}/deepfashion
missing_hint: "DeepFashion is not shipped with cml: download the Category and Attribute Prediction benchmark (Anno/, Eval/, img/) and pass data.root=/path/to/it, or paths.shared_data=/path/to/datasets holding deepfashion/ (now ${paths.shared_data}; CML_SHARED_DATA sets it too)"
left_right: null
train_split: train
val_split: val
test_split: test
heatmap_size: null      # heatmap side px; null: the model's input_size / heatmap_stride
sigma: 3.0              # heatmap Gaussian sigma in input pixels
bbox_enlarge: 1.0
on_error: skip
swap_if_better: false
cross_dataset: false          # skip bad samples and report them at the end (raise = stop at the first)
# k-fold runs and subsets: image file names to keep (null = all) and to leave out
include: null
exclude: null
