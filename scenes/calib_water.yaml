# Underwater calibration images: a 12x9 ChArUco board at 40 poses in pure
# water, seen through the flat ports, lit by two point lights in the water
# beside the ports (ambient light does not reach through the water), laser
# off. Ground truth per frame: gt/NNNNNN.npz with T_L_B, corner_ids,
# corners_L and the exact refracted corner pixels corners_uv_left /
# corners_uv_right.
#
# The port distance shows only in the off-axis, depth-dependent bending, so
# the boards are close (centre 0.2-0.6 m) and only partly in view, their
# corners reaching the image corners: measured 1-sigma of d from the corner
# noise 0.13-0.14 mm instead of 0.24 mm with 30 whole boards at 0.35-0.7 m,
# and half the leverage of an air-stage lens error on d (docs/notes.md,
# calibration). The poses are calib.port.port_board_poses
# (min_visible 0.4, tilt 10-45 deg, both lights in front of the face),
# alternately planned for the left camera (seed 1) and the right (seed 2):
#   port_board_poses(board, K, 1280, 1024, port, 20, seed, T_L_C=I or T_L_R,
#                    distance_range_m=(0.2, 0.6), lights_m=<the two lights>)
name: ChArUco board in water
seed: 0
rig: rov_scanner               # scenes/rigs/rov_scanner.yaml
water: pure                    # preset (scenes/water.py)
targets:
  - type: board
    name: charuco
    pattern: charuco
    squares: [12, 9]           # columns, rows: 0.30 m x 0.225 m, 88 inner corners
    square_m: 0.025
    marker_m: 0.019
    dictionary: DICT_5X5_100
    px_per_square: 128
    albedo: 0.8
sequence:
  board_poses:
    board: charuco
    frame_rate_hz: 10
    poses:                     # T_L_B: position (m), extrinsic x-y-z Euler angles (deg)
      - {position_m: [-0.09908, -0.24889, 0.40528], rotation_deg: [6.1927, 20.6719, 14.1098]}
      - {position_m: [-0.07076, 0.01529, 0.39746], rotation_deg: [-33.0767, 11.9423, -17.7359]}
      - {position_m: [-0.13293, -0.21291, 0.29884], rotation_deg: [-10.3800, -16.2193, 12.7495]}
      - {position_m: [-0.03208, -0.08944, 0.15137], rotation_deg: [22.9797, -11.3174, 5.5732]}
      - {position_m: [-0.16889, 0.00473, 0.29948], rotation_deg: [-21.3888, -19.9768, -6.2300]}
      - {position_m: [0.00744, 0.02259, 0.40516], rotation_deg: [-16.3266, 0.5228, -7.0495]}
      - {position_m: [-0.02763, -0.09103, 0.15801], rotation_deg: [32.5273, -19.1042, -0.5359]}
      - {position_m: [0.13197, -0.04472, 0.48979], rotation_deg: [-18.9555, 17.9899, 5.6180]}
      - {position_m: [-0.31074, -0.11429, 0.65273], rotation_deg: [-30.5756, 11.4269, 12.7354]}
      - {position_m: [-0.00942, -0.08334, 0.40803], rotation_deg: [-40.2720, -10.9294, 8.8980]}
      - {position_m: [-0.23212, 0.04766, 0.53808], rotation_deg: [-32.9394, 16.3399, -20.7043]}
      - {position_m: [-0.04727, 0.01181, 0.50095], rotation_deg: [17.8475, 0.4929, -17.6813]}
      - {position_m: [-0.09947, 0.04004, 0.57443], rotation_deg: [-15.4378, 6.4381, -19.7037]}
      - {position_m: [0.07473, -0.16028, 0.24784], rotation_deg: [11.4054, 19.6623, 23.4142]}
      - {position_m: [0.01363, -0.00225, 0.55842], rotation_deg: [-10.1612, -1.3400, 6.6766]}
      - {position_m: [0.08359, -0.13802, 0.49049], rotation_deg: [-11.7605, 10.5400, 3.5724]}
      - {position_m: [0.04345, -0.18798, 0.60332], rotation_deg: [-27.9141, 27.1755, 13.9899]}
      - {position_m: [0.17627, -0.07337, 0.49181], rotation_deg: [-17.5074, 21.1675, 17.5250]}
      - {position_m: [-0.13452, -0.06636, 0.29549], rotation_deg: [-6.9322, 8.3765, 7.2974]}
      - {position_m: [-0.15567, -0.08389, 0.32878], rotation_deg: [-8.5300, -6.0378, -15.3881]}
      - {position_m: [0.00321, 0.07692, 0.67959], rotation_deg: [-27.0588, 26.1036, -19.3601]}
      - {position_m: [0.01271, -0.15228, 0.37747], rotation_deg: [-41.4951, 6.6409, 18.0117]}
      - {position_m: [-0.03530, -0.09526, 0.44901], rotation_deg: [-13.8371, 29.2842, 10.3307]}
      - {position_m: [0.14421, 0.02640, 0.36706], rotation_deg: [43.2196, -11.3645, 1.0705]}
      - {position_m: [-0.16020, -0.11332, 0.39282], rotation_deg: [-16.5993, 9.3576, -20.5745]}
      - {position_m: [0.07487, -0.12658, 0.45363], rotation_deg: [-39.0103, -14.4472, 7.5845]}
      - {position_m: [-0.07547, -0.08806, 0.27344], rotation_deg: [24.0217, 6.0684, 8.7165]}
      - {position_m: [-0.08941, -0.13382, 0.50833], rotation_deg: [0.8863, 9.1998, 18.4485]}
      - {position_m: [-0.12816, -0.02112, 0.34501], rotation_deg: [-11.8155, -22.9817, -3.5434]}
      - {position_m: [-0.07170, -0.21908, 0.51234], rotation_deg: [-6.6185, 11.7819, 20.3723]}
      - {position_m: [-0.16042, -0.18150, 0.28677], rotation_deg: [-29.8185, -4.9180, 22.5362]}
      - {position_m: [-0.13237, -0.05101, 0.53357], rotation_deg: [8.4847, -10.8961, -2.0256]}
      - {position_m: [-0.03931, -0.02299, 0.53913], rotation_deg: [-32.3801, -11.4533, 3.3515]}
      - {position_m: [0.01739, -0.04382, 0.46694], rotation_deg: [4.0799, 13.9887, -4.2944]}
      - {position_m: [-0.09725, -0.24822, 0.57263], rotation_deg: [-13.0382, 15.7403, 13.8050]}
      - {position_m: [-0.05423, -0.07415, 0.44656], rotation_deg: [-25.8301, 10.7075, 5.4041]}
      - {position_m: [-0.04285, -0.08781, 0.57324], rotation_deg: [-16.0003, -17.9162, 22.3804]}
      - {position_m: [0.08690, 0.00815, 0.34574], rotation_deg: [7.6892, -16.0248, -20.5438]}
      - {position_m: [-0.28417, -0.07935, 0.29816], rotation_deg: [31.7765, -18.3059, -7.8261]}
      - {position_m: [-0.12909, -0.18628, 0.41755], rotation_deg: [34.6857, -1.9425, -10.0079]}
lights:                        # in L; in the water in front of the ports' outer faces (z > 0.03 m)
  - {position_m: [-0.30, 0.0, 0.05], intensity_w_per_sr: 100.0}   # 0.3 m left of the left port
  - {position_m: [0.4373, 0.0, 0.05], intensity_w_per_sr: 100.0}  # 0.3 m right of the right port
render:
  spp: 16
  sampler: multijitter
  resolution_scale: 1.0        # 1280x1024
  laser: false
