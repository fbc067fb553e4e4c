"""matplotlib for figures written to files: the Agg backend, chosen in one place; a figure saved as PNG."""
from __future__ import annotations

import io
from pathlib import Path

from bsl_base.atomic import atomic_write_bytes

__all__ = ["pyplot", "save_figure"]


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display needed; imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi: int = 110) -> Path:
    """Render ``fig`` to PNG and write it to ``path`` atomically; the figure is closed."""
    plt = pyplot()
    path = Path(path)
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path
