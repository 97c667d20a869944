# CPU-size network: the same code at a quarter of the width and a 128 px input.
_target_: cml.models.build_model
name: small
num_categories: 50
num_attributes: 0
input_size: 128
# spatial_softmax: per-map logits trained by cross-entropy (cml.models.losses); gaussian: Liu & Lu's MSE maps
heatmap_output: spatial_softmax
