category: Tee
garment: tee
landmarks_m:
  left_collar: [-0.08499, 0.28738]
  right_collar: [0.08499, 0.28738]
  left_sleeve: [-0.37315, 0.08513]
  right_sleeve: [0.37315, 0.08513]
  left_hem: [-0.23996, -0.37251]
  right_hem: [0.23996, -0.37251]
source: {made_by: cml-make-template, garment: tee, spacing_m: 0.05, camera: top, state: flat}
