"""Exports of rendered datasets to the formats the field's tools read:
ROS 2 bags (:mod:`bsl_export.rosbag`), the ASL/EuRoC folder layout
(:mod:`bsl_export.euroc`) and Kalibr's target YAML and ROS 1 bag
(:mod:`bsl_export.kalibr`). It reads datasets with :mod:`bsl_dataset.reader`; the layers it
may import are in docs/architecture.md (never bsl)."""
