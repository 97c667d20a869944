# The paper network: VGG16 with A-ORConv (4 orientations) conv1-conv4, S-ORAlign, landmark + attention branches.
_target_: cml.models.build_model
name: cml_vgg16_orn
num_categories: 50
num_attributes: 0
input_size: 224
# spatial_softmax: per-map logits trained by cross-entropy (cml.models.losses); gaussian: Liu & Lu's MSE maps
heatmap_output: spatial_softmax
