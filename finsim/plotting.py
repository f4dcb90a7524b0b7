"""One helper the figure-writing modules share: save a matplotlib figure as a PNG.

Not a step of the data flow; imported lazily by the modules that draw (matplotlib is
imported by them, in their functions, with the Agg backend).
"""

from __future__ import annotations

from pathlib import Path


def save_png(fig, path, dpi: int = 110) -> Path:
    """Lay out ``fig``, write it to ``path`` (parent folders made), close it; returns the path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
