# stereograsp: ROS camera_info. rectification_matrix: p_rect = R p_camera; projection_matrix: P = K' [I | t], t in metres.
image_width: 1280
image_height: 720
camera_name: left
camera_matrix:
  rows: 3
  cols: 3
  data: [912.4, 0.0, 641.3, 0.0, 911.8, 358.9, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.118, 0.047, 0.0006, -0.0003, 0.009]
rectification_matrix:
  rows: 3
  cols: 3
  data: [0.9998264340870376, 0.01666377390144969, -0.008331886950723797, -0.016650327146714505, 0.9998599611805082, 0.0016806647551642316, 0.008358726380595273, -0.0015416444055726254, 0.9999638768604696]
projection_matrix:
  rows: 3
  cols: 4
  data: [842.019785040579, 0.0, 672.4140933063353, 0.0, 0.0, 842.019785040579, 360.4364539978586, 0.0, 0.0, 0.0, 1.0, 0.0]
