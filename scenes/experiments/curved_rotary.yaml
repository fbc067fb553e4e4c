# Table VI (paper Sec. VI-D2): mobile mapping of a curved surface (a bottle:
# a cylinder of radius 0.08 m, 0.3 m tall, on the floor of a 4 x 3 x 1.5 m
# pool) while the rig turns in place by 30 deg about the vertical (6 s,
# smootherstep, 0.5 s rests), 0.6 m from the bottle.
# Frames: W z-up, pool floor z = 0, water surface z = 1.4 m; the rig starts
# looking 15 deg to the right of the bottle and ends 15 deg to its left.
name: curved surface in rotary motion (Table VI)
seed: 0
rig: rov_scanner
rig_pose: {position_m: [-0.6, 0.0, 0.3], rotation_deg: [-90.0, 0.0, -105.0]}
water: clear
targets:
  - type: tank
    name: pool
    size_m: [4.0, 1.5, 3.0]
    albedo: 0.4
    pose: {position_m: [0.0, 0.0, 0.75], rotation_deg: [-90.0, 0.0, 0.0]}
  - type: cylinder             # axis along W z, standing on the floor
    name: bottle
    radius_m: 0.08
    length_m: 0.3
    albedo: 0.7
    pose: {position_m: [0.0, 0.0, 0.15]}
motion:
  rotation: {angle_deg: 30.0, axis: [0.0, 0.0, 1.0], frame: world, duration_s: 6.0, hold_s: 0.5}
navigation: {water: fresh, surface_z_m: 1.4}
sequence:
  sine: {amplitude_deg: 13.5, frequency_hz: 10.3, frame_rate_hz: 100.0}
  frames: 100
render: {spp: 4, resolution_scale: 0.25}
