# Tables VII / VIII, free motion row, and Fig. 12 (paper Sec. VI-D3): long
# free motion (seeded sums of sines, 120 s) in the 5 x 4 x 1.5 m pool of
# Sec. VI-A with boxes on the floor. The DVL looks at the floor (about 0.7 m).
# Frames: W z-up, pool floor z = 0, water surface z = 1.4 m.
name: free motion in the pool (Tables VII/VIII, Fig. 12)
seed: 0
rig: rov_scanner
rig_pose: {position_m: [-0.5, 0.0, 0.75], rotation_deg: [-90.0, 0.0, -90.0]}
water: clear
targets:
  - type: tank
    name: pool
    size_m: [5.0, 1.5, 4.0]
    albedo: 0.4
    pose: {position_m: [0.0, 0.0, 0.75], rotation_deg: [-90.0, 0.0, 0.0]}
  - {type: box, name: box_0, size_m: [0.4, 0.4, 0.5], albedo: 0.6,
     pose: {position_m: [1.2, 0.6, 0.25], rotation_deg: [0.0, 0.0, 15.0]}}
  - {type: box, name: box_1, size_m: [0.5, 0.3, 0.3], albedo: 0.6,
     pose: {position_m: [1.5, -0.8, 0.15], rotation_deg: [0.0, 0.0, -30.0]}}
  - {type: box, name: box_2, size_m: [0.3, 0.3, 0.6], albedo: 0.6,
     pose: {position_m: [0.8, -0.1, 0.3], rotation_deg: [0.0, 0.0, 40.0]}}
motion:
  random:
    duration_s: 120.0
    seed: 7
    translation_amplitude_m: [0.8, 0.8, 0.2]
    rotation_amplitude_deg: [4.0, 4.0, 25.0]
    frequency_hz: [0.01, 0.05]
    n_sines: 3
    ramp_s: 5.0
    frame: world
navigation: {water: fresh, surface_z_m: 1.4}
sequence:
  sine: {amplitude_deg: 13.5, frequency_hz: 10.3, frame_rate_hz: 100.0}
  frames: 100
render: {spp: 4, resolution_scale: 0.25}
