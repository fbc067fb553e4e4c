"""The dataset format (docs/dataset.md): codecs, manifest and journal, writer, reader, verify, moving-rig folder."""
