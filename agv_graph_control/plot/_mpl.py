"""Matplotlib plumbing shared by the figures: figure creation, saving as PNG and SVG, showing.

Figures are built as :class:`matplotlib.figure.Figure` objects without pyplot, so
that they render headless (Agg) and display in notebooks; pyplot is used only
when :func:`enable_show` was called (``agv plot ... --show``).
"""

from __future__ import annotations

import os
import sys

import matplotlib

_USE_PYPLOT = False

#: Colours of the six cells in disc-sector order (D12, D32, D31, D21, D23, D13).
CELL_COLORS = ("#8dd3c7", "#ffffb3", "#bebada", "#fb8072", "#80b1d3", "#fdb462")
#: Colours of the three edges e1, e2, e3 (used for fins and for the Y-graph).
EDGE_COLORS = {1: "#1b9e77", 2: "#d95f02", 3: "#7570b3"}
#: Colour of things excluded from C (the collision set).
COLLISION_COLOR = "#d62728"


def display_available() -> bool:
    """True if an interactive window can be opened (a display on Linux; always elsewhere)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def enable_show() -> None:
    """Make :func:`new_figure` create pyplot figures, so :func:`show` can open windows.

    Raises
    ------
    RuntimeError
        If no display is available.
    """
    global _USE_PYPLOT
    if not display_available():
        raise RuntimeError("--show needs a display (DISPLAY or WAYLAND_DISPLAY is not set); "
                           "write the picture to a file with --out PATH instead")
    _USE_PYPLOT = True


def new_figure(figsize=(8, 6)):
    """A new figure (pyplot-managed only after :func:`enable_show`)."""
    if _USE_PYPLOT:
        from matplotlib import pyplot as plt

        return plt.figure(figsize=figsize)
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def show() -> None:
    """Open the windows of the pyplot figures made since :func:`enable_show`."""
    from matplotlib import pyplot as plt

    plt.show()


def output_paths(out: str | os.PathLike) -> tuple[str, str]:
    """The PNG and SVG paths of an output name: ``a/b`` or ``a/b.png`` or ``a/b.svg`` -> ``a/b.png, a/b.svg``."""
    out = os.fspath(out)
    if not os.path.basename(out) or os.path.isdir(out):
        raise ValueError(f"output {out!r} is a folder; give a file name in it, e.g. "
                         f"{os.path.join(out, 'picture')!r} (picture.png and picture.svg are written)")
    root, ext = os.path.splitext(out)
    if ext.lower() not in (".png", ".svg"):
        if ext:
            raise ValueError(f"output {out!r}: give a name ending in .png or .svg, or no extension "
                             "(both a PNG and an SVG are written)")
        root = out
    return root + ".png", root + ".svg"


def save_figure(fig, out: str | os.PathLike, dpi: int = 130) -> tuple[str, str]:
    """Write a figure as PNG and SVG next to each other.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    out : path
        Output name, with or without ``.png``/``.svg``.

    Returns
    -------
    (png_path, svg_path)
    """
    png, svg = output_paths(out)
    folder = os.path.dirname(png)
    if folder:
        os.makedirs(folder, exist_ok=True)
    fig.savefig(png, dpi=dpi, bbox_inches="tight")
    # A fixed salt and no date keep regenerated SVGs byte-identical (clean diffs of docs/figures).
    with matplotlib.rc_context({"svg.hashsalt": "agv_graph_control"}):
        fig.savefig(svg, bbox_inches="tight", metadata={"Date": None})
    return png, svg


__all__ = ["CELL_COLORS", "EDGE_COLORS", "COLLISION_COLOR", "display_available", "enable_show",
           "new_figure", "show", "output_paths", "save_figure", "matplotlib"]
