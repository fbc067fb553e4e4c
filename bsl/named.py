"""Geometry errors (which know nothing of files) named after the file they came from."""
from __future__ import annotations

import contextlib


@contextlib.contextmanager
def named_after(path):
    """A :class:`recon.rig.RigGeometryError` or :class:`renderer.groundtruth.HousingError` raised inside
    gets ``path`` (the scene or rig file) in front of its message."""
    from recon.rig import RigGeometryError
    from renderer.groundtruth import HousingError

    try:
        yield
    except (RigGeometryError, HousingError) as e:
        raise type(e)(f"{path}: {e}") from None
