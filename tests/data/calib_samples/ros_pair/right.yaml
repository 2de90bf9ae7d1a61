image_width: 640
image_height: 480
camera_name: narrow_stereo/right
camera_matrix:
  rows: 3
  cols: 3
  data: [536.2, 0.0, 334.5, 0.0, 536.0, 242.1, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.27, 0.08, -0.0007, 0.0004, 0.01]
rectification_matrix:
  rows: 3
  cols: 3
  data: [0.999804266500775, -0.00918017273080873, -0.017525784304270677, 0.00921395107619342, 0.9999558438083584, 0.0018475765422595839, 0.017508049360588935, -0.002008696628789345, 0.9998447046143919]
projection_matrix:
  rows: 3
  cols: 4
  data: [510.0, 0.0, 320.0, -61.109961266556205, 0.0, 510.0, 240.0, -1.634767658970169e-14, 0.0, 0.0, 1.0, 0.0]
