"""The dataset format: codecs, manifest and journal, writer, reader, verify, the render self-check, the moving-rig folder (docs/dataset.md)."""
