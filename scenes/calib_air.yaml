# In-air calibration images: a ChArUco board held at 20 seeded poses in front
# of the rig, no water and no ports (the cameras look straight into air; the
# ground truth is the pinhole model), lit by a uniform ambient environment,
# laser off. Ground truth per frame: gt/NNNNNN.npz with T_L_B, corner_ids,
# corners_L and the exact corner pixels corners_uv_left / corners_uv_right.
name: ChArUco board in air
seed: 0
rig: rov_scanner               # scenes/rigs/rov_scanner.yaml
water: null                    # in air
targets:
  - type: board
    name: charuco
    pattern: charuco
    squares: [8, 6]            # columns, rows: 0.32 m x 0.24 m, 35 inner corners
    square_m: 0.04
    marker_m: 0.03
    dictionary: DICT_5X5_100
    px_per_square: 128         # texture resolution (bilinear)
    albedo: 0.8                # white squares; black ones are 0.03
sequence:
  board_poses:
    board: charuco
    random: {count: 20, seed: 0, distance_range_m: [0.5, 1.1], max_tilt_deg: 40}
    frame_rate_hz: 10
render:
  spp: 16
  sampler: multijitter         # stratified pixel samples: clean corner edges at 16 spp
  resolution_scale: 1.0        # 1280x1024
  laser: false                 # calibration images: no projector
  port: false                  # no port faces: camera in air looking at air
  ambient_radiance: 80.0       # W m^-2 sr^-1: white squares at ~45 % of full scale (exposure 0.2 ms, f/8)
