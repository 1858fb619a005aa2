"""Generate every README figure: ``python -m agv_graph_control.plot.figures OUTDIR``.

Writes PNG and SVG of: the Y-graph, the configuration space with its fins, the
coordinates and docking zones, the circulating flow with orbits, the navigation
field, and one pattern's limit cycle (when the pattern fields are available);
with ``--recording FILE`` also the picture of that recorded run.
"""

from __future__ import annotations

import argparse
import os
import sys

#: The word whose limit cycle the README shows.
PATTERN_WORD = "(x1)(y2)(x3)"
#: The goal of the navigation picture (MATH.md section 6.2 example).
NAVIGATION_GOAL = "x=e1:0.6,y=e3:0.3"


def generate(outdir: str, recording: str | None = None, log=print) -> list:
    """Write the figures into ``outdir``; returns the paths written."""
    from matplotlib.figure import Figure  # noqa: F401  (fail early if matplotlib is missing)

    from agv_graph_control.plot import (plot_cells, plot_cspace, plot_field, plot_graph, plot_run,
                                        save_figure)
    from agv_graph_control.ygraph.circulating_flow import CirculatingFlow
    from agv_graph_control.ygraph.navigation import NavigationField

    os.makedirs(outdir, exist_ok=True)
    written = []

    def emit(fig, name):
        paths = save_figure(fig, os.path.join(outdir, name))
        written.extend(paths)
        log(f"wrote {paths[0]} and {paths[1]}")

    emit(plot_graph(title="The Y-graph: junction v0, stations v1, v2, v3, edges e_i from v0 to v_i"), "ygraph")
    emit(plot_cspace(), "cspace")
    emit(plot_cells(), "cells")
    emit(plot_field(CirculatingFlow(), starts=["x=e1:0.12,y=e2:0.05", "x=e2:0.3,y=e2:0.6"], duration=24.0,
                    title="The circulating flow: every orbit leaves the fins, spirals out and docks\n"
                          "the twelve symbols in the cyclic order (numbers: order of the blue orbit)"),
         "circulating")
    nav = NavigationField.from_string(NAVIGATION_GOAL)
    emit(plot_field(nav, duration=40.0, title=f"Navigation field to the goal {nav.goal}"), "navigation")
    try:
        from agv_graph_control.plot.fields import make_field

        field, title = make_field("pattern", PATTERN_WORD)
    except ValueError as exc:
        log(f"skipped the pattern figure: {exc}")
    else:
        emit(plot_field(field, starts=["x=e1:0.3,y=e2:0.2", "x=e2:0.3,y=e2:0.6"], duration=40.0,
                        title=f"The limit cycle of the {title}"), "pattern")
    if recording:
        emit(plot_run(recording), "run")
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agv_graph_control.plot.figures",
                                     description="Generate the README figures as PNG and SVG.")
    parser.add_argument("outdir", help="output folder (created if needed)")
    parser.add_argument("--recording", default=None, help="also draw this recorded run as run.png/svg")
    args = parser.parse_args(argv)
    generate(args.outdir, args.recording)
    return 0


if __name__ == "__main__":
    sys.exit(main())
