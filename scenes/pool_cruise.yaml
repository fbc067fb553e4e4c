# Target-area cruising (paper Sec. VI-E1): the 5 x 4 x 1.5 m pool of Sec. VI-A,
# empty; the three target circles (radius 0.15 m, centres (1, 1), (1.5, -0.25),
# (0, -0.5)) and the vehicle's start are in pool_cruise.mission.yaml (the scene
# schema has no place for them; nav.cruise.load_mission reads that file).
# Frames: W is z-up (gravity -z); the pool floor is z = 0, its rim z = 1.5 m, the
# water surface z = 1.4 m; the pool is centred on W's origin (x in [-2.5, 2.5],
# y in [-2, 2]), the paper's target coordinates taken as W's x, y.
# The vehicle starts at (-1, 0, 0.5) heading +x (our choice; the paper gives no
# start); rig_pose is then T_W_L0 = T_W_V0 T_V_L with nav.vehicle.DEFAULT_T_V_L
# (camera 0.25 m ahead of V's origin and 0.0687 m to its left, looking forward,
# level: L's x = -W y, y = -W z, z = W x).
name: pool cruise (Sec. VI-E1)
seed: 0
rig: rov_scanner
rig_pose: {position_m: [-0.75, 0.0687, 0.5], rotation_deg: [-90.0, 0.0, -90.0]}
water: clear
targets:
  - type: tank                 # 5 m (x) by 4 m (y), 1.5 m deep, open top; local -y is up
    name: pool
    size_m: [5.0, 1.5, 4.0]
    albedo: 0.4
    pose: {position_m: [0.0, 0.0, 0.75], rotation_deg: [-90.0, 0.0, 0.0]}
navigation:                    # paper rates (Table I) and default noise
  water: fresh
  surface_z_m: 1.4
sequence:                      # galvo sine drive: +-13.5 deg mechanical, the sheet sweeps +-27 deg = the cameras' horizontal field;
                               # 10.3 Hz is not commensurate with the 40 Hz scans; 1 s of frames at 100 Hz
  sine: {amplitude_deg: 13.5, frequency_hz: 10.3, frame_rate_hz: 100.0}
  frames: 100
render:
  spp: 4
  resolution_scale: 0.25
