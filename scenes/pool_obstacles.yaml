# Collision-free navigation (paper Sec. VI-E2): the 5 x 4 x 1.5 m pool of
# Sec. VI-A with three box obstacles (plastic boxes, 0.4 x 0.4 x 0.8 m, standing
# on the floor) on the straight way from the start (-2, -0.5) to the target area
# (2, 0.5); start and target are in pool_obstacles.mission.yaml, which also
# holds the seeded random layout option (random_layout: nav.layout draws boxes
# along the route and replaces these three).
# Frames: W is z-up; pool floor z = 0, rim z = 1.5 m, water surface z = 1.4 m,
# centred on W's origin. The vehicle cruises at z = 0.4 m (hull 0.27-0.53 m),
# below the boxes' tops, so the forward-looking scanner sees them ahead.
# rig_pose = T_W_V0 T_V_L (nav.vehicle.DEFAULT_T_V_L), V0 at (-2, -0.5, 0.4) heading +x.
name: pool obstacles (Sec. VI-E2)
seed: 0
rig: rov_scanner
rig_pose: {position_m: [-1.75, -0.4313, 0.4], rotation_deg: [-90.0, 0.0, -90.0]}
water: clear
targets:
  - type: tank
    name: pool
    size_m: [5.0, 1.5, 4.0]
    albedo: 0.4
    pose: {position_m: [0.0, 0.0, 0.75], rotation_deg: [-90.0, 0.0, 0.0]}
  - type: box
    name: obstacle_0
    size_m: [0.4, 0.4, 0.8]
    albedo: 0.6
    pose: {position_m: [-1.0, -0.25, 0.4], rotation_deg: [0.0, 0.0, 10.0]}
  - type: box
    name: obstacle_1
    size_m: [0.4, 0.4, 0.8]
    albedo: 0.6
    pose: {position_m: [0.2, 0.1, 0.4], rotation_deg: [0.0, 0.0, -25.0]}
  - type: box
    name: obstacle_2
    size_m: [0.4, 0.4, 0.8]
    albedo: 0.6
    pose: {position_m: [1.1, 0.2, 0.4], rotation_deg: [0.0, 0.0, 40.0]}
navigation:
  water: fresh
  surface_z_m: 1.4
sequence:                      # +-13.5 deg mechanical: the sheet sweeps the cameras' +-27 deg; 10.3 Hz vs 40 Hz scans
  sine: {amplitude_deg: 13.5, frequency_hz: 10.3, frame_rate_hz: 100.0}
  frames: 100
render:
  spp: 4
  resolution_scale: 0.25
