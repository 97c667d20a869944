category: Sweater
garment: long_sleeve
landmarks_m:
  left_collar: [-0.08499, 0.39436]
  right_collar: [0.08499, 0.39436]
  left_sleeve: [-0.52607, -0.12883]
  right_sleeve: [0.52607, -0.12883]
  left_hem: [-0.24996, -0.26553]
  right_hem: [0.24996, -0.26553]
source: {made_by: cml-make-template, garment: long_sleeve, spacing_m: 0.05, camera: top,
  state: flat}
