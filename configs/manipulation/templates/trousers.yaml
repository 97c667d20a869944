category: Jeans
garment: trousers
landmarks_m:
  left_waistline: [-0.18997, 0.48992]
  right_waistline: [0.18997, 0.48992]
  left_hem: [-0.14998, -0.48992]
  right_hem: [0.14998, -0.48992]
source: {made_by: cml-make-template, garment: trousers, spacing_m: 0.05, camera: top,
  state: flat}
