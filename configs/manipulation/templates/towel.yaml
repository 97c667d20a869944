category: none
garment: towel
landmarks_m:
  left_collar: [-0.24996, 0.16997]
  right_collar: [0.24996, 0.16997]
  left_hem: [-0.24996, -0.16997]
  right_hem: [0.24996, -0.16997]
source: {made_by: cml-make-template, garment: towel, spacing_m: 0.05, camera: top,
  state: flat}
