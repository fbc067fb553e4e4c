# Three planes meeting at the angles of the paper's Table IV (alpha-beta 84.15,
# alpha-gamma 89.40, beta-gamma 88.30 deg), as the end wall, right wall and
# floor of a 1.5 x 0.4 x 0.4 m tank of clear water (Sec. VI-C). The rig looks
# down the tank; the planes are 0.4-0.9 m away. Frames: OpenCV-style world =
# the left camera (x right, y down, z forward).
name: tank planes (Table III / IV)
seed: 0
rig: rov_scanner
water: clear
targets:
  - type: plane                # alpha: end wall, normal tilted 0.6 deg about x
    name: alpha
    size_m: [0.8, 0.8]
    albedo: 0.6
    pose: {position_m: [0.0, 0.0, 0.8], rotation_deg: [179.4, 0.0, 0.0]}
  - type: plane                # beta: right wall, tilted to meet alpha at 84.15 deg
    name: beta
    size_m: [0.9, 0.9]
    albedo: 0.6
    pose: {position_m: [0.2, 0.0, 0.45], rotation_deg: [1.7, -95.835005716004, 0.0]}
  - type: plane                # gamma: floor (y down is "down"), normal -y
    name: gamma
    size_m: [0.9, 0.9]
    albedo: 0.6
    pose: {position_m: [0.0, 0.2, 0.45], rotation_deg: [90.0, 0.0, 0.0]}
  - type: plane                # the left wall of the tank (not evaluated)
    name: left_wall
    size_m: [0.9, 0.9]
    albedo: 0.5
    pose: {position_m: [-0.2, 0.0, 0.45], rotation_deg: [0.0, 90.0, 0.0]}
sequence:                      # mechanical mirror angles; the sheet turns by twice these
  galvo_angles_deg: [-8.5, -8.0, -7.5, -7.0, -6.5, -6.0, -5.5, -5.0, -4.5, -4.0, -3.5, -3.0, -2.5, -2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 6.5, 7.0]
render:
  spp: 16
  resolution_scale: 0.5        # 640x512: the demo fits in minutes on 2 cores
