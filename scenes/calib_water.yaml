# Underwater calibration images: the ChArUco board of calib_air.yaml at 20
# seeded poses in pure water, seen through the flat ports, lit by two point
# lights in the water beside the ports (ambient light does not reach through
# the water), laser off. Ground truth per frame: gt/NNNNNN.npz with T_L_B,
# corner_ids, corners_L and the exact refracted corner pixels
# corners_uv_left / corners_uv_right.
name: ChArUco board in water
seed: 0
rig: rov_scanner               # scenes/rigs/rov_scanner.yaml
water: pure                    # preset (scenes/water.py)
targets:
  - type: board
    name: charuco
    pattern: charuco
    squares: [12, 9]           # columns, rows: 0.30 m x 0.225 m, 88 inner corners
    square_m: 0.025            # denser and closer than in air: the port distance shows only in the
    marker_m: 0.019            # off-axis bending, so corners near the image edges matter
    dictionary: DICT_5X5_100
    px_per_square: 128
    albedo: 0.8
sequence:
  board_poses:
    board: charuco
    # the whole board stays inside the left view with the water's index as a margin
    random: {count: 30, seed: 0, distance_range_m: [0.35, 0.7], max_tilt_deg: 40}
    frame_rate_hz: 10
lights:                        # in L; in the water in front of the ports' outer faces (z > 0.03 m)
  - {position_m: [-0.30, 0.0, 0.05], intensity_w_per_sr: 100.0}   # 0.3 m left of the left port
  - {position_m: [0.4373, 0.0, 0.05], intensity_w_per_sr: 100.0}  # 0.3 m right of the right port
render:
  spp: 16
  sampler: multijitter
  resolution_scale: 1.0        # 1280x1024
  laser: false
