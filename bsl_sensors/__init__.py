"""Navigation sensors: IMU, DVL and pressure synthesis along a trajectory, their datasheet presets, all on one clock."""
