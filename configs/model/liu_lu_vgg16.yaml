# Liu & Lu baseline: the same network on a plain VGG16 (no orientations).
_target_: cml.models.build_model
name: liu_lu_vgg16
num_categories: 50
num_attributes: 0
input_size: 224
# spatial_softmax: per-map logits trained by cross-entropy (cml.models.losses); gaussian: Liu & Lu's MSE maps
heatmap_output: spatial_softmax
