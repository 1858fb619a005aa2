"""Picture of a recorded run: its orbit in the configuration space and its time series."""

from __future__ import annotations

import math

import numpy as np

from . import geometry as geo
from ._mpl import COLLISION_COLOR, new_figure


def _symbol_k(value):
    """Symbol index of a recorded symbol (index or name), None if it is not a symbol."""
    from agv_graph_control.grammar.symbols import SYMBOLS, symbol_index

    if value is None or isinstance(value, bool):
        return None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        k = int(value)
        return k if 0 <= k < len(SYMBOLS) and k == value else None
    try:
        return symbol_index(str(value))
    except ValueError:
        return None


def run_geometry(recording):
    """What :func:`plot_run` draws, from a :class:`~agv_graph_control.recording.Recording`.

    Returns
    -------
    dict
        ``cspace`` (the series of ``Recording.cspace_series`` plus planar
        ``X``, ``Y`` of the disc model and the ``fin`` mask), ``docks`` (list of
        (t, symbol index) from the event records, in order), ``other_events``
        ((t, text) of the events that are not docking symbols), ``stops``
        (protective-stop intervals) and ``vehicles`` (``vehicle_series``).
    """
    cs = recording.cspace_series()
    fin = np.array([str(c).startswith("fin") for c in cs["cell"]], dtype=bool)
    r = np.where(fin, np.nan, cs["r"])
    X, Y = geo.disc_point(r, cs["theta"])
    docks = []
    other = []
    from agv_graph_control.control.payloads import event_symbol

    for rec in recording.of_kind("event"):
        # A recorded docking event carries the detector's index beside the name (nodes/monitor).
        k = _symbol_k(event_symbol(rec))
        if k is not None:
            docks.append((float(rec["t"]), k))
        else:
            text = rec.get("text") or rec.get("symbol") or "event"
            other.append((float(rec["t"]), str(text)))
    return {"cspace": {**cs, "X": X, "Y": Y, "fin": fin}, "docks": docks, "other_events": other,
            "stops": recording.protective_stops(), "vehicles": recording.vehicle_series()}


def _intervals(t, mask):
    """Maximal runs of True in ``mask`` as (t_start, t_end)."""
    out = []
    start = None
    for i, m in enumerate(mask):
        if m and start is None:
            start = t[i]
        elif not m and start is not None:
            out.append((start, t[i]))
            start = None
    if start is not None:
        out.append((start, t[-1]))
    return out


def plot_run(recording, title: str | None = None, max_marked_docks: int = 24):
    """Draw a recorded run: orbit on the disc D, separation, Phi and AGV positions over time.

    Parameters
    ----------
    recording : Recording or path
        A run recording (``agv monitor --record``) or its file name.
    title : str, optional
    max_marked_docks : int
        Number the first this-many docking events on the disc.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig.agv_run`` holds :func:`run_geometry` of the recording.
    """
    from matplotlib.collections import LineCollection

    from agv_graph_control.grammar.symbols import SYMBOLS
    from agv_graph_control.recording import read_recording

    from .field_plot import _draw_disc_frame

    if not hasattr(recording, "records"):
        recording = read_recording(recording)
    g = run_geometry(recording)
    cs = g["cspace"]
    t = cs["t"]
    fig = new_figure((14.0, 7.6))
    ax = fig.add_axes([0.02, 0.08, 0.48, 0.82])
    _draw_disc_frame(ax)
    if len(t) > 1:
        pts = np.column_stack([cs["X"], cs["Y"]])
        segs = np.stack([pts[:-1], pts[1:]], axis=1)
        ok = np.all(np.isfinite(segs), axis=(1, 2))
        lc = LineCollection(segs[ok], cmap="viridis", linewidths=2.0, zorder=5)
        lc.set_array(0.5 * (t[:-1] + t[1:])[ok])
        lc.set_clim(t[0], t[-1])
        ax.add_collection(lc)
        cb = fig.colorbar(lc, ax=ax, fraction=0.035, pad=0.01, shrink=0.7)
        cb.set_label("time [s]")
        finite = np.nonzero(np.isfinite(cs["X"]))[0]
        if len(finite):
            ax.plot(cs["X"][finite[0]], cs["Y"][finite[0]], "o", ms=8, color="white", mec="black", zorder=8)
            ax.plot(cs["X"][finite[-1]], cs["Y"][finite[-1]], "s", ms=7, color="black", zorder=8)
    for (t0, t1, _reason) in g["stops"]:
        sel = (t >= t0) & (t <= t1)
        if np.any(sel):
            ax.plot(cs["X"][sel], cs["Y"][sel], "x", color=COLLISION_COLOR, ms=6, mew=1.6, zorder=7)
    numbers: dict = {}
    for m, (td, k) in enumerate(g["docks"][:max_marked_docks]):
        numbers.setdefault(k, []).append(str(m + 1))
    for k, labels in numbers.items():
        ang = k * math.pi / 6
        ax.plot(math.cos(ang), math.sin(ang), "*", ms=12, color="gold", mec="black", zorder=9)
        ax.text(0.86 * math.cos(ang), 0.86 * math.sin(ang), ",".join(labels), fontsize=8, ha="center",
                va="center", zorder=10, bbox={"fc": "white", "ec": "#333333", "lw": 0.6, "pad": 0.25,
                                               "boxstyle": "round"})
    hdr = recording.header
    desc = ", ".join(f"{k}={hdr[k]}" for k in ("field", "word", "goal", "graph") if k in hdr)
    ax.set_title(title or f"Recorded run{': ' + desc if desc else ''}\norbit in D (white dot: start, "
                 "black square: end, red x: protective stop, stars: docks in order)", fontsize=10)

    series = [("separation", cs["separation"], "along-graph separation"), ("phi", cs["phi"], "Phi")]
    vehicles = g["vehicles"]
    n_axes = len(series) + (1 if vehicles else 0)
    axes = []
    h = 0.82 / n_axes
    for i in range(n_axes):
        axes.append(fig.add_axes([0.58, 0.08 + (n_axes - 1 - i) * h + 0.03, 0.4, h - 0.06],
                                 sharex=axes[0] if axes else None))
    for axi, (key, values, label) in zip(axes, series):
        axi.plot(t, values, "-", color="C0", lw=1.4)
        axi.set_ylabel(label, fontsize=9)
    if vehicles:
        axv = axes[-1]
        for j, (agv, s) in enumerate(vehicles.items()):
            axv.plot(s["t"], s["position"], "-", lw=1.3, color=f"C{j + 1}", label=str(agv))
            changes = [i for i in range(1, len(s["edge"])) if s["edge"][i] != s["edge"][i - 1]]
            for i in [0] + changes:
                axv.text(s["t"][i], s["position"][i], str(s["edge"][i]), fontsize=7, color=f"C{j + 1}",
                         va="bottom")
        axv.set_ylabel("position on edge", fontsize=9)
        axv.legend(fontsize=8, loc="upper right")
    fin_spans = _intervals(t, cs["fin"]) if len(t) else []
    for axi in axes:
        for (t0, t1, _reason) in g["stops"]:
            axi.axvspan(t0, t1, color=COLLISION_COLOR, alpha=0.18, lw=0)
        for (t0, t1) in fin_spans:
            axi.axvspan(t0, t1, color="#999999", alpha=0.15, lw=0)
        for td, k in g["docks"]:
            axi.axvline(td, color="goldenrod", lw=0.7, alpha=0.8)
        for te, _text in g["other_events"]:
            axi.axvline(te, color="#555555", lw=0.6, ls=":")
        axi.grid(alpha=0.3)
        axi.tick_params(labelsize=8)
    if axes:
        top = axes[0]
        for td, k in g["docks"][:max_marked_docks]:
            top.annotate(SYMBOLS[k], (td, 1.0), xycoords=("data", "axes fraction"), fontsize=6.5,
                         rotation=90, va="bottom", ha="center", color="goldenrod")
        axes[-1].set_xlabel("time [s]")
        for axi in axes[:-1]:
            axi.tick_params(labelbottom=False)
        axes[0].set_title("red bands: protective stops; grey bands: on a fin; gold lines: docking events",
                          fontsize=9, pad=34)
    fig.agv_run = g
    return fig
