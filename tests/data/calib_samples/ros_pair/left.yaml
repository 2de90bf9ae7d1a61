image_width: 640
image_height: 480
camera_name: narrow_stereo/left
camera_matrix:
  rows: 3
  cols: 3
  data: [534.8, 0.0, 335.7, 0.0, 535.1, 240.6, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.28, 0.09, 0.0012, -0.0003, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [0.9998210097821937, -0.00718038351357749, 0.017504013560113302, 0.007214123454748525, 0.9999722383898998, -0.0018651735236578791, -0.01749013495929442, 0.0019911157906188867, 0.9998450533142692]
projection_matrix:
  rows: 3
  cols: 4
  data: [510.0, 0.0, 320.0, 0.0, 0.0, 510.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
