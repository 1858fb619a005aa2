"""Pictures (matplotlib; the only package that imports it).

Every function returns a :class:`matplotlib.figure.Figure`, built without
pyplot, so it renders headless and displays in notebooks; write it with
:func:`save_figure` (PNG and SVG).

* :func:`plot_graph`: a guide-path graph in its planar embedding.
* :func:`plot_cspace`: the configuration space of two AGVs on the Y-graph in R^3.
* :func:`plot_cells`: the coordinates on D and the twelve docking zones.
* :func:`plot_field`: a field on D and the fins, with simulated orbits.
* :func:`plot_fin_pattern`: a word's cycle through the fins in the three-dimensional picture of C.
* :func:`plot_run`: a recorded run (``agv monitor --record``).

The geometry behind the pictures (numpy only) is in :mod:`.geometry`.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "plot_graph": "graph_plot",
    "graph_geometry": "graph_plot",
    "plot_cspace": "cspace_plot",
    "plot_cells": "cspace_plot",
    "plot_field": "field_plot",
    "plot_fin_pattern": "fin_pattern_plot",
    "simulate_orbits": "field_plot",
    "parse_start": "field_plot",
    "plot_run": "run_plot",
    "run_geometry": "run_plot",
    "save_figure": "_mpl",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        module = importlib.import_module(f".{_EXPORTS[name]}", __name__)
        return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
