# Mission for pool_obstacles.yaml (nav.cruise.MissionSpec): reach one target area
# past the boxes. With random_layout, nav.layout.mission_scene replaces the scene's
# boxes by a seeded layout (pass another seed per run for a set of layouts):
# `bsl navigate scenes/pool_obstacles.yaml --layout-seed N` (without it the scene's own boxes).
scene: pool_obstacles.yaml
start: {position_m: [-2.0, -0.5, 0.4], yaw_deg: 0.0}
targets:
  radius_m: 0.15
  centres_m: [[2.0, 0.5]]
order: given
timeout_s: 300.0
speed_m_s: 0.1
random_layout:
  count: 3
  seed: 0
  size_range_m: [0.3, 0.5]
  height_m: 0.8
  keep_clear_m: 0.8
  gap_m: 0.6
  wall_margin_m: 0.6
  corridor_m: 0.4
