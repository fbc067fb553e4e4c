# Camera-DVL calibration (paper Sec. III-B, Fig. 8): exciting free motion
# (rotation about all three axes) in front of a structured corner of the pool
# (two walls, the floor and three boxes) so GICP between local maps sees 3-D
# structure. The experiment renders two independent motions (motion seeds):
# one to calibrate T_L_D, one held out to compare it with a 'physical
# measurement' (the truth perturbed by 1 cm and 2 deg).
# Frames: W z-up, pool floor z = 0, water surface z = 1.4 m.
name: camera-DVL calibration (Fig. 8)
seed: 0
rig: rov_scanner
rig_pose: {position_m: [0.6, 0.4, 0.7], rotation_deg: [-90.0, 0.0, -60.0]}
water: clear
targets:
  - type: tank
    name: pool
    size_m: [4.0, 1.5, 3.0]
    albedo: 0.4
    pose: {position_m: [0.0, 0.0, 0.75], rotation_deg: [-90.0, 0.0, 0.0]}
  - {type: box, name: box_0, size_m: [0.3, 0.4, 0.5], albedo: 0.6,
     pose: {position_m: [1.4, 0.9, 0.25], rotation_deg: [0.0, 0.0, 20.0]}}
  - {type: box, name: box_1, size_m: [0.4, 0.3, 0.3], albedo: 0.6,
     pose: {position_m: [1.0, 1.2, 0.15], rotation_deg: [0.0, 0.0, -35.0]}}
  - {type: box, name: box_2, size_m: [0.25, 0.25, 0.7], albedo: 0.6,
     pose: {position_m: [1.6, 0.4, 0.35], rotation_deg: [0.0, 0.0, 5.0]}}
motion:
  random:
    duration_s: 40.0
    seed: 1
    translation_amplitude_m: [0.15, 0.15, 0.1]
    rotation_amplitude_deg: [12.0, 12.0, 20.0]
    frequency_hz: [0.05, 0.2]
    n_sines: 3
    ramp_s: 2.0
    frame: body
navigation: {water: fresh, surface_z_m: 1.4}
sequence:
  sine: {amplitude_deg: 13.5, frequency_hz: 10.3, frame_rate_hz: 100.0}
  frames: 100
render: {spp: 4, resolution_scale: 0.25}
