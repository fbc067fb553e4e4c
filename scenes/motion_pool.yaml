# The rig moving in a pool (a small version of the paper's 5 x 4 x 1.5 m pool,
# Sec. VI-D): a straight run forward and slightly down towards a box on the
# floor and a tilted panel, as in the linear-motion mapping of Table V.
# Frames: W is z-up (gravity -z; the pool floor is z = 0, the water surface
# z = 1.4 m). The rig looks along W +x with the cameras level (L: x = -W y,
# y = -W z (down), z = W x); the DVL of Table II then looks down at the
# floor from about 0.78 m.
name: motion pool (straight run)
seed: 0
rig: rov_scanner
rig_pose: {position_m: [-1.2, 0.0, 0.8], rotation_deg: [-90.0, 0.0, -90.0]}
water: clear
targets:
  - type: tank                 # 4 m (x) by 3 m (y), 1.5 m deep, open top; local -y is up
    name: pool
    size_m: [4.0, 1.5, 3.0]
    albedo: 0.4
    pose: {position_m: [0.0, 0.0, 0.75], rotation_deg: [-90.0, 0.0, 0.0]}
  - type: box                  # an obstacle on the floor, 0.9-1.3 m ahead of the start
    name: box
    size_m: [0.4, 0.5, 0.5]
    albedo: 0.6
    pose: {position_m: [0.0, 0.15, 0.25], rotation_deg: [0.0, 0.0, 20.0]}
  - type: plane                # a panel facing the rig (normal -x, tilted up by 10 deg)
    name: panel
    size_m: [1.0, 1.2]
    albedo: 0.6
    pose: {position_m: [0.6, -0.4, 0.7], rotation_deg: [0.0, -80.0, 0.0]}
motion:
  straight:                    # 0.6 m forward and 0.1 m down (L's z and y), 1 s rests
    displacement_m: [0.0, 0.1, 0.6]
    frame: body
    duration_s: 6.0
    hold_s: 1.0
navigation:                    # paper rates (Table I) and default noise; see README / scenes/schema.py
  water: fresh
  surface_z_m: 1.4
sequence:                      # galvo sine drive; frames cover the 8 s motion at 100 Hz
  sine: {amplitude_deg: 10.0, frequency_hz: 10.3, frame_rate_hz: 100.0}   # 10.3 Hz: not aliased by the 40 Hz scans
  frames: 800
render:
  spp: 4
  resolution_scale: 0.25
