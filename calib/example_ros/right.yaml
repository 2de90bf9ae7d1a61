# stereograsp: ROS camera_info. rectification_matrix: p_rect = R p_camera; projection_matrix: P = K' [I | t], t in metres.
image_width: 1280
image_height: 720
camera_name: right
camera_matrix:
  rows: 3
  cols: 3
  data: [915.1, 0.0, 636.2, 0.0, 914.6, 362.4, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.121, 0.051, -0.0004, 0.0002, 0.007]
rectification_matrix:
  rows: 3
  cols: 3
  data: [0.9989541323221756, 0.01476776200781974, -0.043273025335995655, -0.014837483624587927, 0.999889085762681, -0.001290446573850608, 0.04324916873350759, 0.0019311597422982725, 0.9990624505134351]
projection_matrix:
  rows: 3
  cols: 4
  data: [842.019785040579, 0.0, 672.4140933063353, -101.05991476123877, 0.0, 842.019785040579, 360.4364539978586, -2.8181593943649535e-14, 0.0, 0.0, 1.0, 1.8301332671555315e-16]
