"""``agv plot``: pictures of graphs, of the configuration space, of fields and of recorded runs.

Every picture is written as PNG and SVG (``--out PATH``; the extension is
optional) or opened in a window (``--show``, where a display exists).
"""

from __future__ import annotations

import argparse
import math
import sys

#: Largest --dpi: print quality is 300 to 600; beyond this a figure's pixels exhaust the memory.
MAX_DPI = 1200

from agv_graph_control.cli._common import error
from agv_graph_control.plot.fields import FIELD_KINDS as _FIELD_KINDS


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "plot", help="draw graphs, the configuration space, fields and recorded runs",
        description="Draw a picture as PNG and SVG (--out) or in a window (--show).")
    sub = parser.add_subparsers(dest="plot_command", metavar="PICTURE")

    def common(p, default_out):
        p.add_argument("--out", default=default_out, metavar="PATH",
                       help=f"output name; PATH.png and PATH.svg are written (default: {default_out})")
        p.add_argument("--show", action="store_true", help="open a window instead of writing files")
        p.add_argument("--dpi", type=int, default=130, help=f"PNG resolution, 1 to {MAX_DPI} (default 130)")
        p.set_defaults(func=_handle)

    p = sub.add_parser("graph", help="a guide-path graph in its planar embedding",
                       description="Draw a guide-path graph: edges with their direction, vertices, "
                       "stations (the graph's stations, else its leaves).")
    p.add_argument("--graph", default="Y", metavar="FILE",
                   help="'Y' (default), a YAML or Open-RMF file, or a bundled layout name")
    p.add_argument("--level", default=None, help="Open-RMF level to import")
    p.add_argument("--allow-disconnected", action="store_true",
                   help="draw a disconnected graph too (as agv graph show --allow-disconnected)")
    common(p, "graph")

    p = sub.add_parser("cspace", help="the configuration space in R^3: disc of six cells with six fins",
                       description="The configuration space of two AGVs on the Y-graph embedded in R^3 "
                       "(Theorem thm_Space): the punctured hexagonal disc D of six cells and the "
                       "six triangular fins on the branch lines.")
    p.add_argument("--elev", type=float, default=30.0, help="view elevation in degrees")
    p.add_argument("--azim", type=float, default=-75.0, help="view azimuth in degrees")
    common(p, "cspace")

    p = sub.add_parser("cells", help="coordinates on D and the twelve docking zones",
                       description="The coordinate system on D (six squares glued along the axes, "
                       "branch lines, lines |x| = |y|) and the twelve docking zones on its boundary.")
    common(p, "cells")

    p = sub.add_parser("field", help="a field on D and the fins with simulated orbits",
                       description="Draw a field on the disc D and on the fins, with simulated "
                       "orbits over it and the docking zones they touch, in order. KIND is "
                       "circulating, pattern WORD (e.g. '(x1)(y1)') or navigate GOAL "
                       "(e.g. 'x=e1:0.6,y=e3:0.3').")
    p.add_argument("kind", metavar="KIND", help="circulating | pattern | navigate")
    p.add_argument("argument", nargs="?", default=None, metavar="WORD|GOAL",
                   help="the word of 'pattern' or the goal of 'navigate'")
    p.add_argument("--start", action="append", default=None, metavar="x=EDGE:DIST,y=EDGE:DIST",
                   help="an orbit start (repeatable); default: three starts, one of them on a fin")
    p.add_argument("--no-orbits", action="store_true", help="draw the field only")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated time of each orbit (default 24 for circulating, 40 otherwise)")
    common(p, "field")

    p = sub.add_parser("run", help="a recorded run: orbit, separation and Phi over time",
                       description="Draw a run recorded with 'agv monitor --record FILE' or 'agv run --record FILE': its orbit in "
                       "the configuration space, separation and Phi over time, protective stops "
                       "and docking events; for a fleet run (agv run FLEET_CONFIG --record FILE) every AGV's "
                       "path on the layout, the least separation over time, each AGV's protective stops "
                       "and the orders done.")
    p.add_argument("recording", metavar="RECORDING", help="the recording file (JSON lines)")
    common(p, "run")
    p = sub.add_parser("fleet", help="a fleet run: layout, AGVs, routes, junction regions (and a GIF)",
                       description="Simulate a fleet run (agv simulate fleet's simulator) and draw it: "
                       "the layout with its junction regions (discs of radius delta) and stations, "
                       "the AGVs and their routes to their goals, at several instants; --gif also "
                       "writes the run as an animation (needs Pillow).")
    p.add_argument("--graph", default="warehouse", metavar="FILE",
                   help="a YAML or Open-RMF file, or a bundled layout name (default warehouse)")
    p.add_argument("--agvs", type=int, default=8, help="fleet size (default 8)")
    p.add_argument("--duration", type=float, default=120.0, help="simulated seconds (default 120)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the start stations, and of the orders unless --orders (default 0)")
    from .simulate_fleet import add_run_arguments

    add_run_arguments(p, orders_default=None)
    p.add_argument("--frames", type=int, default=4, help="snapshots in the picture, 1 to 8 (default 4)")
    p.add_argument("--gif", default=None, metavar="PATH", help="also write the run as a GIF (PATH ends in .gif)")
    common(p, "fleet")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def _fail(message: str) -> int:
    error(message)
    return 2


def _handle(args: argparse.Namespace) -> int:
    """Draw, with matplotlib's warnings of characters its font lacks said once, in one line."""
    import re
    import warnings

    with warnings.catch_warnings(record=True) as caught:   # the filters in force still apply
        rc = _draw(args)
    missing = set()
    for w in caught:
        m = re.match(r"Glyph (\d+) .*missing from font", str(w.message))
        if m:
            missing.add(chr(int(m.group(1))))
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    if missing:
        print(f"agv plot: warning: the font has no glyph for {''.join(sorted(missing))} (in the names): "
              "drawn as boxes; install a font that has them (e.g. fonts-noto-cjk) and matplotlib uses it",
              file=sys.stderr)
    return rc


def _draw(args: argparse.Namespace) -> int:
    if not 0 < args.dpi <= MAX_DPI:
        return _fail(f"--dpi {args.dpi}: must be an integer from 1 to {MAX_DPI}, e.g. 130 (300 for print)")
    from agv_graph_control.plot import _mpl

    if args.show:
        try:
            _mpl.enable_show()
        except RuntimeError as exc:
            return _fail(str(exc))
    else:
        try:
            _mpl.output_paths(args.out)
        except ValueError as exc:
            return _fail(str(exc))
    what = args.plot_command
    try:
        fig = _build(what, args)
    except ValueError as exc:  # includes GraphError, RecordingError, WordError
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"cannot read {exc.filename}: {exc.strerror}")
    if args.show:
        _mpl.show()
        return 0
    try:
        png, svg = _mpl.save_figure(fig, args.out, dpi=args.dpi)
    except MemoryError:
        return _fail(f"not enough memory to draw the picture at --dpi {args.dpi}; give a smaller --dpi, "
                     "e.g. 130")
    except OSError as exc:
        return _fail(f"cannot write {exc.filename or args.out}: {exc.strerror or exc}; give --out in a "
                     "writable folder")
    print(f"wrote {png} and {svg}")
    return 0


def _build(what: str, args):
    if what == "graph":
        from agv_graph_control.graph import load_graph
        from agv_graph_control.plot.graph_plot import plot_graph

        graph = load_graph(args.graph, level=args.level, allow_disconnected=args.allow_disconnected)
        return plot_graph(graph)
    if what == "cspace":
        from agv_graph_control.plot.cspace_plot import plot_cspace

        for name in ("elev", "azim"):
            if not math.isfinite(getattr(args, name)):
                raise ValueError(f"--{name} must be a finite angle in degrees, got {getattr(args, name)}")
        return plot_cspace(elev=args.elev, azim=args.azim)
    if what == "cells":
        from agv_graph_control.plot.cspace_plot import plot_cells

        return plot_cells()
    if what == "field":
        from agv_graph_control.plot.field_plot import parse_start, plot_field

        from agv_graph_control.plot.fields import make_field

        field, title = make_field(args.kind, args.argument)
        duration = args.duration if args.duration is not None else (24.0 if args.kind == "circulating" else 40.0)
        if not duration > 0 or duration > 1e4:
            raise ValueError(f"--duration {duration}: must be in (0, 10000] time units")
        starts = [] if args.no_orbits else (None if args.start is None else [parse_start(s) for s in args.start])
        if args.kind == "pattern" and field.word.orientation == 0:
            # not monotone: the cycle through the fins, in the three-dimensional picture of C
            from agv_graph_control.plot.field_plot import DEFAULT_STARTS, simulate_orbits
            from agv_graph_control.plot.fin_pattern_plot import plot_fin_pattern

            starts = DEFAULT_STARTS if starts is None else starts
            orbits = simulate_orbits(field, [parse_start(s) if isinstance(s, str) else s for s in starts], duration)
            return plot_fin_pattern(field.controller, title=title, orbits=orbits)
        return plot_field(field, starts=starts, duration=duration, title=title)
    if what == "fleet":
        return _fleet(args)
    if what == "run":
        from agv_graph_control.plot.run_plot import plot_run
        from agv_graph_control.recording import read_recording

        rec = _read_run(args.recording)
        if rec.header.get("fleet") or not _on_the_y_graph(rec.header):
            # The configuration-space panels are the Y-graph's: a run on another layout (mode
            # single) is drawn as its paths on that layout, as a fleet run is.
            from agv_graph_control.plot.fleet_plot import plot_fleet_recording

            return plot_fleet_recording(rec)
        return plot_run(rec)
    raise ValueError(f"unknown picture {what!r}")


def _read_run(path: str):
    """The recording at ``path``; one whose last line was cut off (a run killed while writing) is
    read up to it (`recording.read_recording_so_far`), with a warning, instead of refused."""
    from agv_graph_control.recording import RecordingError, read_recording, read_recording_so_far

    try:
        rec = read_recording(path)
        if not rec.records:
            print(f"agv plot run: warning: {path} has its header and no record (nothing was heard: did the "
                  "run start?); the picture is empty", file=sys.stderr)
        return rec
    except RecordingError as exc:
        try:
            rec = read_recording_so_far(path)
        except RecordingError:
            rec = None
        if rec is None or not rec.records:
            raise exc from None
        print(f"agv plot run: warning: {exc}: its last line is incomplete (the run was cut short while "
              f"writing); drawing its {len(rec.records)} complete records", file=sys.stderr)
        return rec


def _on_the_y_graph(header: dict) -> bool:
    """Whether a recording's graph is the Y-graph (two AGVs, its configuration space to draw)."""
    from agv_graph_control.graph import load_graph, ygraph
    from agv_graph_control.nodes.run_config import _graph_signature as signature

    spec = str(header.get("graph", "Y"))
    if spec == "Y":
        return True
    try:
        g = load_graph(spec)
    except (OSError, ValueError):
        return True   # unreadable now: the Y-graph picture says what it can
    return signature(g) == signature(ygraph())


def _fleet(args):
    from agv_graph_control.fleet import Simulator
    from agv_graph_control.plot.fleet_plot import animate_fleet_run, plot_fleet_run

    from .simulate_fleet import prepare_run

    if not 1 <= args.frames <= 8:
        raise ValueError(f"--frames {args.frames}: must be 1..8")
    if args.gif and not str(args.gif).lower().endswith(".gif"):
        raise ValueError(f"--gif {args.gif}: give a path ending in .gif (the animation is a GIF)")
    if not 0 < args.duration <= 3600:
        raise ValueError(f"--duration {args.duration}: must be in (0, 3600] seconds")
    layout, method, spec, settings = prepare_run(args)
    sim = Simulator(layout, method, args.agvs, spec, settings, record_every=1.0)
    result = sim.run()
    fig = plot_fleet_run(layout, result, settings.separation, frames=args.frames)
    if result.stuck:   # the picture's title says it too
        print(f"agv plot fleet: warning: the run had a {' and a '.join(result.stuck)} (as agv simulate fleet reports "
              "it); its picture says so in the title", file=sys.stderr)
    if args.gif:
        try:
            print(f"wrote {animate_fleet_run(layout, result, args.gif, settings.separation)}")
        except RuntimeError as exc:
            error(str(exc))
    return fig
