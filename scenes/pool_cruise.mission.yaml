# Mission for pool_cruise.yaml (nav.cruise.MissionSpec): the three target circles
# of the paper's Sec. VI-E1, visited in order on the fused estimate.
scene: pool_cruise.yaml
start: {position_m: [-1.0, 0.0, 0.5], yaw_deg: 0.0}   # V's origin in W; rig_pose = T_W_V0 T_V_L
targets:
  radius_m: 0.15
  centres_m: [[1.0, 1.0], [1.5, -0.25], [0.0, -0.5]]
order: given
target_timeout_s: 240.0
timeout_s: 600.0
speed_m_s: 0.1
