# A matte plane 1 m in front of the rig in clear water: the default scene
# of `bsl render` and the physics tests.
name: plane at 1 m, clear water
seed: 0
rig: rov_scanner               # scenes/rigs/rov_scanner.yaml
water: clear                   # preset (see scenes/water.py) or {absorption_per_m, scattering_per_m, hg_g}
targets:
  - type: plane
    name: wall
    size_m: [2.0, 2.0]
    albedo: 0.5
    pose: {position_m: [0.07, 0.0, 1.0], rotation_deg: [0.0, 0.0, 0.0]}
sequence:
  galvo_angles_deg: [-5.0, 0.0, 5.0]   # mechanical; the sheet turns by twice these
render:
  spp: 16
  resolution_scale: 0.5        # 640x512
