# Table V (paper Sec. VI-D1): mobile mapping of a plane in linear motion.
# A 1.2 x 1.2 m panel stands 0.9 m ahead of the rig in a 4 x 3 x 1.5 m pool;
# the rig runs 1.0 m sideways past it (8 s, smootherstep, 1 s rests) while the
# galvo sweeps. Frames: W z-up, pool floor z = 0, water surface z = 1.4 m.
# The rig looks along W +x, level (L: x = -W y, y = -W z, z = W x), so a body
# displacement of -1.0 m along L's x is +1.0 m along W y.
name: plane in linear motion (Table V)
seed: 0
rig: rov_scanner
rig_pose: {position_m: [-0.9, -0.5, 0.75], rotation_deg: [-90.0, 0.0, -90.0]}
water: clear
targets:
  - type: tank
    name: pool
    size_m: [4.0, 1.5, 3.0]
    albedo: 0.4
    pose: {position_m: [0.0, 0.0, 0.75], rotation_deg: [-90.0, 0.0, 0.0]}
  - type: plane                # normal -x (towards the rig); local x = W z, local y = W y
    name: panel
    size_m: [1.2, 1.2]
    albedo: 0.6
    pose: {position_m: [0.0, 0.0, 0.75], rotation_deg: [0.0, -90.0, 0.0]}
motion:
  straight: {displacement_m: [-1.0, 0.0, 0.0], frame: body, duration_s: 8.0, hold_s: 1.0}
navigation: {water: fresh, surface_z_m: 1.4}
sequence:                      # +-13.5 deg mechanical: the sheet sweeps the cameras' +-27 deg; 10.3 Hz vs 40 Hz scans
  sine: {amplitude_deg: 13.5, frequency_hz: 10.3, frame_rate_hz: 100.0}
  frames: 100
render: {spp: 4, resolution_scale: 0.25}
