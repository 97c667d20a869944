category: Skirt
garment: skirt
landmarks_m:
  left_waistline: [-0.17997, 0.27496]
  right_waistline: [0.17997, 0.27496]
  left_hem: [-0.27996, -0.27496]
  right_hem: [0.27996, -0.27496]
source: {made_by: cml-make-template, garment: skirt, spacing_m: 0.05, camera: top,
  state: flat}
