category: Tank
garment: tank
landmarks_m:
  left_collar: [-0.08999, 0.25623]
  right_collar: [0.08999, 0.25623]
  left_sleeve: [-0.20997, 0.10745]
  right_sleeve: [0.20997, 0.10745]
  left_hem: [-0.20997, -0.36368]
  right_hem: [0.20997, -0.36368]
source: {made_by: cml-make-template, garment: tank, spacing_m: 0.05, camera: top,
  state: flat}
