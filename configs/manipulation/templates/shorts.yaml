category: Shorts
garment: shorts
landmarks_m:
  left_waistline: [-0.19997, 0.23996]
  right_waistline: [0.19997, 0.23996]
  left_hem: [-0.13998, -0.23996]
  right_hem: [0.13998, -0.23996]
source: {made_by: cml-make-template, garment: shorts, spacing_m: 0.05, camera: top,
  state: flat}
