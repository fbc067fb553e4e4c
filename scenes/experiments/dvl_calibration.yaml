# Camera-DVL calibration (paper Sec. III-B, Fig. 8): "some structured scenes".
# A 2.4 x 2.8 x 1.4 m tank with a field of nine small tilted boxes on its
# floor; the rig looks 45 deg down at the field from 0.9 m and hovers at 80
# seeded waypoints around it (turned by up to 20 deg about each axis about a
# pivot on the field, moved by up to 0.1 m), scanning a local map during each
# 1 s hold: no motion inside a map, 3-D structure in each, and every pair of
# maps overlaps. Between holds the DVL dead-reckons. The experiment runs two
# independent motions (waypoint seeds): one calibrates T_L_D, the other is
# held out to compare it with a 'physical measurement' (truth perturbed by
# 1 cm, 2 deg).
# Frames: W z-up, tank floor z = 0, water surface z = 1.3 m; the rig starts
# at (0, -0.35, 0.65) looking along +y, 45 deg down (L: x = W x).
name: camera-DVL calibration (Fig. 8)
seed: 0
rig: rov_scanner
rig_pose: {position_m: [0.0, -0.35, 0.65], rotation_deg: [-135.0, 0.0, 0.0]}
water: clear
targets:
  - type: tank
    name: tank
    size_m: [2.4, 1.4, 2.8]
    albedo: 0.4
    pose: {position_m: [0.0, 0.0, 0.7], rotation_deg: [-90.0, 0.0, 0.0]}
  - {type: box, name: box_0, size_m: [0.108, 0.108, 0.091], albedo: 0.6,
     pose: {position_m: [-0.183, 0.103, 0.045], rotation_deg: [-5.8, -4.6, 4.1]}}
  - {type: box, name: box_1, size_m: [0.063, 0.120, 0.099], albedo: 0.6,
     pose: {position_m: [-0.186, 0.296, 0.050], rotation_deg: [23.7, 19.9, 76.0]}}
  - {type: box, name: box_2, size_m: [0.084, 0.090, 0.101], albedo: 0.6,
     pose: {position_m: [-0.196, 0.473, 0.050], rotation_deg: [-11.4, 19.0, 5.8]}}
  - {type: box, name: box_3, size_m: [0.101, 0.112, 0.074], albedo: 0.6,
     pose: {position_m: [0.024, 0.152, 0.037], rotation_deg: [-24.1, 10.4, 0.1]}}
  - {type: box, name: box_4, size_m: [0.090, 0.086, 0.072], albedo: 0.6,
     pose: {position_m: [-0.011, 0.318, 0.036], rotation_deg: [-9.2, -17.5, 62.9]}}
  - {type: box, name: box_5, size_m: [0.087, 0.108, 0.074], albedo: 0.6,
     pose: {position_m: [-0.011, 0.488, 0.037], rotation_deg: [0.4, 0.3, 21.3]}}
  - {type: box, name: box_6, size_m: [0.061, 0.116, 0.065], albedo: 0.6,
     pose: {position_m: [0.191, 0.122, 0.033], rotation_deg: [22.6, -5.0, 84.3]}}
  - {type: box, name: box_7, size_m: [0.093, 0.074, 0.104], albedo: 0.6,
     pose: {position_m: [0.180, 0.311, 0.052], rotation_deg: [-1.8, -13.9, 57.7]}}
  - {type: box, name: box_8, size_m: [0.066, 0.102, 0.098], albedo: 0.6,
     pose: {position_m: [0.163, 0.488, 0.049], rotation_deg: [-15.3, -5.5, 71.8]}}
motion:                        # hover and scan: 80 seeded waypoints about the box field, 1 s holds, 1.2 s moves
  stop_and_go:
    waypoints: 80
    seed: 1
    rotation_amplitude_deg: [20.0, 20.0, 20.0]
    translation_amplitude_m: [0.1, 0.1, 0.1]
    pivot_m: [0.0, -0.035, 0.884]    # the middle of the box field, (0, 0.3, 0.05) in W
    move_s: 1.2
    hold_s: 1.0
navigation: {water: fresh, surface_z_m: 1.3}
sequence:
  sine: {amplitude_deg: 13.5, frequency_hz: 10.3, frame_rate_hz: 100.0}
  frames: 100
render: {spp: 4, resolution_scale: 0.25}
