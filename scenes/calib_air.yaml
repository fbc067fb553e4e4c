# In-air calibration images: a 12x9 ChArUco board at 40 poses in front of the
# rig, no water and no ports (the cameras look straight into air; the ground
# truth is the pinhole model), lit by a uniform ambient environment, laser
# off. Ground truth per frame: gt/NNNNNN.npz with T_L_B, corner_ids,
# corners_L and the exact corner pixels corners_uv_left / corners_uv_right.
#
# The port stage inherits the air stage's lens error (the port distance moves
# ~1-2 mm per 1e-3 of k1), so the boards are close (centre 0.25-0.6 m) and
# only partly in view, their corners reaching the image corners where the
# distortion is largest: the 8x6 board at 0.5-1.1 m, whole board in view,
# left k1 at 1-sigma 8e-4 and the stereo bundle's port distance at 0.19 mm;
# these views, ~2e-4 and ~0.10 mm (docs/notes.md, calibration). The poses are
# calib.port.port_board_poses with port=None (pinhole; min_visible 0.4, tilt
# 10-45 deg), alternately planned for the left camera (seed 3) and the right
# (seed 4):
#   port_board_poses(board, K, 1280, 1024, None, 20, seed, T_L_C=I or T_L_R,
#                    distance_range_m=(0.25, 0.6))
# A view planned for one camera may show the other only a few corners, or one
# row of them: calib.stereo skips such views in that camera.
name: ChArUco board in air
seed: 0
rig: rov_scanner               # scenes/rigs/rov_scanner.yaml
water: null                    # in air
targets:
  - type: board
    name: charuco
    pattern: charuco
    squares: [12, 9]           # columns, rows: 0.30 m x 0.225 m, 88 inner corners
    square_m: 0.025
    marker_m: 0.019
    dictionary: DICT_5X5_100
    px_per_square: 128         # texture resolution (bilinear)
    albedo: 0.8                # white squares; black ones are 0.03
sequence:
  board_poses:
    board: charuco
    frame_rate_hz: 10
    poses:                     # T_L_B: position (m), extrinsic x-y-z Euler angles (deg)
      - {position_m: [-0.22666, -0.04145, 0.27631], rotation_deg: [-19.9206, -15.6914, 1.8297]}
      - {position_m: [0.02922, 0.09209, 0.51617], rotation_deg: [3.3870, -23.7892, 13.0074]}
      - {position_m: [-0.05366, -0.20972, 0.22726], rotation_deg: [12.6720, -21.8148, 1.4544]}
      - {position_m: [0.13892, -0.12789, 0.35506], rotation_deg: [9.5469, 22.3534, 15.0158]}
      - {position_m: [0.06732, -0.13359, 0.57312], rotation_deg: [-12.3510, 16.1680, -24.1939]}
      - {position_m: [-0.07275, 0.12183, 0.50720], rotation_deg: [28.6597, -13.9926, 5.9385]}
      - {position_m: [-0.22823, -0.22621, 0.66280], rotation_deg: [-3.1761, 26.3185, 11.5547]}
      - {position_m: [0.14364, -0.31407, 0.50005], rotation_deg: [9.0808, -26.8467, 18.6683]}
      - {position_m: [-0.11803, -0.09663, 0.27526], rotation_deg: [-38.4638, -19.9353, -6.1595]}
      - {position_m: [-0.11583, -0.06788, 0.28099], rotation_deg: [10.8360, -29.4883, -13.2103]}
      - {position_m: [-0.20338, -0.00630, 0.35256], rotation_deg: [27.3837, -28.9967, -0.1151]}
      - {position_m: [-0.03055, -0.01689, 0.59438], rotation_deg: [-15.9772, -5.4406, -1.0863]}
      - {position_m: [0.05082, -0.17530, 0.44949], rotation_deg: [2.5466, -13.3447, 15.4416]}
      - {position_m: [-0.12427, -0.21316, 0.40686], rotation_deg: [-23.0855, -5.3627, 11.7795]}
      - {position_m: [-0.15479, -0.16409, 0.49224], rotation_deg: [-38.3386, 14.1618, -15.0535]}
      - {position_m: [0.08263, -0.07797, 0.27759], rotation_deg: [-20.5588, -11.5045, -4.8368]}
      - {position_m: [-0.17527, -0.09183, 0.42219], rotation_deg: [33.6884, 13.9352, 15.5881]}
      - {position_m: [-0.07517, -0.07269, 0.53596], rotation_deg: [23.8190, -4.1127, -9.2830]}
      - {position_m: [0.08661, -0.19389, 0.57623], rotation_deg: [-34.8338, 28.3549, -3.4961]}
      - {position_m: [-0.25470, -0.09921, 0.58547], rotation_deg: [-6.7876, 15.9426, -19.8276]}
      - {position_m: [0.05771, 0.05729, 0.39051], rotation_deg: [17.1820, -15.4121, -21.0219]}
      - {position_m: [0.07220, -0.22584, 0.45138], rotation_deg: [-5.3087, -35.0179, 2.9080]}
      - {position_m: [-0.19522, -0.05614, 0.26963], rotation_deg: [-9.5444, -25.6442, 17.9028]}
      - {position_m: [-0.21566, -0.06452, 0.48683], rotation_deg: [-16.4560, -15.3615, 8.2279]}
      - {position_m: [-0.00379, -0.26831, 0.55098], rotation_deg: [4.2006, -11.0539, 7.6881]}
      - {position_m: [0.04151, -0.25309, 0.38103], rotation_deg: [20.6558, -12.3555, -2.8851]}
      - {position_m: [-0.12549, -0.00451, 0.45721], rotation_deg: [-27.7012, 10.3136, -16.1327]}
      - {position_m: [0.07995, -0.12015, 0.19495], rotation_deg: [-3.9815, -43.4514, 5.6399]}
      - {position_m: [-0.34305, -0.05600, 0.42417], rotation_deg: [19.2629, 14.2144, -19.1937]}
      - {position_m: [-0.12743, -0.03492, 0.23005], rotation_deg: [28.0089, -0.2630, -5.1835]}
      - {position_m: [-0.26110, 0.02155, 0.31607], rotation_deg: [36.3438, -22.3220, -12.2270]}
      - {position_m: [-0.12468, -0.19075, 0.38261], rotation_deg: [30.6470, -30.7140, 5.8006]}
      - {position_m: [-0.20606, -0.10130, 0.43557], rotation_deg: [-42.0580, -4.4602, 4.5469]}
      - {position_m: [0.04214, -0.28229, 0.47308], rotation_deg: [41.4648, 2.5722, -4.7447]}
      - {position_m: [0.06984, 0.05531, 0.48772], rotation_deg: [-28.1955, -27.6938, -3.9964]}
      - {position_m: [0.16549, -0.16301, 0.53441], rotation_deg: [-19.1262, 20.4779, 2.2868]}
      - {position_m: [-0.21237, -0.19021, 0.37079], rotation_deg: [31.4193, 4.0521, 4.8489]}
      - {position_m: [-0.16930, 0.01191, 0.43868], rotation_deg: [13.4930, 17.1022, 8.2413]}
      - {position_m: [-0.15942, -0.13634, 0.33731], rotation_deg: [-7.5829, 14.0319, -0.3677]}
      - {position_m: [-0.20517, -0.02777, 0.49786], rotation_deg: [17.3278, 4.8074, 21.7716]}
render:
  spp: 16
  sampler: multijitter         # stratified pixel samples: clean corner edges at 16 spp
  resolution_scale: 1.0        # 1280x1024
  laser: false                 # calibration images: no projector
  port: false                  # no port faces: camera in air looking at air
  ambient_radiance: 80.0       # W m^-2 sr^-1: white squares at ~45 % of full scale (exposure 0.2 ms, f/8)
