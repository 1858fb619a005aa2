"""The cycle of a word through the fins, in the three-dimensional picture of the configuration space.

:func:`plot_fin_pattern` draws C as :func:`cspace_plot.plot_cspace` does (D flat, the fins standing
up and down on the branch lines) and over it the reference cycle of a
:class:`~agv_graph_control.patterns.fin_patterns.FinPatternField`: its stretches on the fins (the
jumps: one AGV on the other's edge behind it) thick and coloured, the rest on D dark, the dockings
numbered in the word's order, and optionally simulated orbits.
"""

from __future__ import annotations

import numpy as np

from . import geometry as geo
from .cspace_plot import plot_cspace

#: Colour of the cycle's stretches on the fins, and on D.
FIN_COLOR = "#c2188b"
DISC_COLOR = "#1a237e"


def cycle_points(field, samples: int = 8):
    """The reference cycle as configurations, each straight segment sampled ``samples`` times.

    Returns
    -------
    ix, a, iy, b : ndarray
        Closed (the first point repeated at the end).
    """
    W = field.waypoints
    L = len(W)
    rows = []
    s = np.linspace(0.0, 1.0, samples, endpoint=False)
    for j in range(L):
        p, q = W[j], W[(j + 1) % L]
        # an AGV at v0 at one end takes the edge of the other end (segments never pass v0 inside)
        ex = np.where(s == 0.0, p[0], q[0] if q[0] else p[0]) if p[0] == 0 else np.full(s.shape, p[0])
        ey = np.where(s == 0.0, p[2], q[2] if q[2] else p[2]) if p[2] == 0 else np.full(s.shape, p[2])
        rows.append(np.column_stack([ex, p[1] + s * (q[1] - p[1]), ey, p[3] + s * (q[3] - p[3])]))
    pts = np.vstack(rows + [W[:1]])
    return pts[:, 0].astype(int), pts[:, 1], pts[:, 2].astype(int), pts[:, 3]


def plot_fin_pattern(field, title: str | None = None, orbits=None, elev: float = 28.0, azim: float = -70.0):
    """Three-dimensional picture of a word's cycle through the fins.

    Parameters
    ----------
    field : FinPatternField
    title : str, optional
    orbits : list of dict, optional
        Simulated orbits (``field_plot.simulate_orbits``), drawn thin.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from agv_graph_control.grammar.symbols import SYMBOLS, docked_symbol
    from agv_graph_control.ygraph.configuration import is_fin

    fig = plot_cspace(elev=elev, azim=azim, show_grid=False)
    ax = fig.axes[0]
    for o in orbits or []:
        X, Y, Z = geo.embed_configuration(o["ix"], o["a"], o["iy"], o["b"])
        ax.plot(X, Y, Z, color="#607d8b", lw=0.6, alpha=0.6, zorder=6)
    ix, a, iy, b = cycle_points(field)
    X, Y, Z = geo.embed_configuration(ix, a, iy, b)
    fin = is_fin(ix, iy)
    for j in range(len(X) - 1):
        on_fin = fin[j] or fin[j + 1]
        ax.plot(X[j:j + 2], Y[j:j + 2], Z[j:j + 2], color=FIN_COLOR if on_fin else DISC_COLOR,
                lw=3.2 if on_fin else 1.8, zorder=13 if on_fin else 7, solid_capstyle="round")
    W = field.waypoints
    sym = np.asarray(docked_symbol(W[:, 0].astype(int), W[:, 1], W[:, 2].astype(int), W[:, 3], tol=1e-9))
    starts = np.flatnonzero(field.pause_at)
    WX, WY, WZ = geo.embed_configuration(W[:, 0].astype(int), W[:, 1], W[:, 2].astype(int), W[:, 3])
    first = int(np.argmax([sym[k] == field.letters[0] for k in starts])) if len(starts) else 0
    for n, k in enumerate(np.roll(starts, -first), start=1):
        ax.scatter([WX[k]], [WY[k]], [WZ[k]], s=60, marker="*", color="#ff6f00", zorder=14)
        ax.text(float(WX[k]) * 1.08, float(WY[k]) * 1.08, float(WZ[k]) + 0.06, f"{n} {SYMBOLS[sym[k]]}",
                fontsize=8, color="#e65100", fontweight="bold", zorder=15)
    s = field.summary()
    ax.set_title(title or f"cycle of the word {field.text} through the fins", fontsize=10)
    fig.text(0.5, 0.075, f"Thick magenta: the cycle on the fins ({', '.join(s['fins']) or 'none'}: one AGV on the "
             f"other's edge, behind it). Dark blue: on D. Stars: dockings in the word's order. "
             f"Grid 1/{int(round(1 / s['mesh']))}, {s['waypoints']} waypoints, period on the cycle "
             f"{s['cycle_period']:.4g}, separation >= {s['cycle_min_separation']:.2g}.", ha="center",
             fontsize=8, wrap=True)
    return fig
