"""Pictures of a field on the configuration space with simulated orbits (the paper's fig_field)."""

from __future__ import annotations

import math

import numpy as np

from . import geometry as geo
from ._mpl import CELL_COLORS, COLLISION_COLOR, EDGE_COLORS, new_figure

#: Starts drawn when none are given: one near the collision, one mid-disc, one on a fin.
DEFAULT_STARTS = ("x=e1:0.12,y=e2:0.05", "x=e3:0.2,y=e1:0.55", "x=e2:0.3,y=e2:0.6")


def parse_start(text: str):
    """Parse ``"x=EDGE:DIST,y=EDGE:DIST"`` (``v0`` allowed) into (ix, a, iy, b).

    Raises
    ------
    ValueError
        With what is wrong and an example of what is accepted.
    """
    from agv_graph_control.ygraph.configuration import is_collision, parse_position, split_pair

    x, y = split_pair(text, "start")
    (ix, a), (iy, b) = parse_position(x), parse_position(y)
    if bool(is_collision(ix, a, iy, b)):
        raise ValueError(f"start {text!r} is a collision (both AGVs at one point); separate them, "
                         "e.g. 'x=e1:0.5,y=e2:0.25'")
    return ix, a, iy, b


def simulate_orbits(field, starts, duration: float, dock_tol: float = 1e-3, max_step: float = 0.01):
    """Simulate orbits and convert them for drawing.

    Parameters
    ----------
    field : ConfigurationField
    starts : sequence of (ix, a, iy, b)
    duration : float

    Returns
    -------
    list of dict
        Per start: ``t``, ``ix``, ``a``, ``iy``, ``b`` (sampled trajectory),
        the disc/fin split of :func:`geometry.orbit_to_disc`, ``events`` (the
        docking events (time, symbol index) in order) and ``event_xy`` (the
        disc point of the orbit at each event).
    """
    from agv_graph_control.sim.semiflow import simulate

    if not starts:
        return []
    S = np.array(starts, dtype=float).reshape(-1, 4)
    res = simulate(field, S[:, 0].astype(int), S[:, 1], S[:, 2].astype(int), S[:, 3], float(duration),
                   dock_tol=dock_tol, max_step=max_step, record=True)
    out = []
    for j in range(S.shape[0]):
        tr = np.asarray(res.trajectory[j], dtype=float)
        t, ix, a, iy, b = tr[:, 0], tr[:, 1].astype(int), tr[:, 2], tr[:, 3].astype(int), tr[:, 4]
        d = geo.orbit_to_disc(ix, a, iy, b)
        X, Y = geo.disc_point(d["r"], d["theta"])
        ev = [(float(te), int(k)) for te, k in res.events[j]]
        exy = []
        for te, k in ev:
            i = int(np.clip(np.searchsorted(t, te), 0, len(t) - 1))
            exy.append((float(X[i]), float(Y[i])) if np.isfinite(X[i]) else
                       tuple(float(v) for v in geo.disc_point(1.0, k * math.pi / 6)))
        out.append({"t": t, "ix": ix, "a": a, "iy": iy, "b": b, **d, "X": X, "Y": Y,
                    "events": ev, "event_xy": exy, "min_separation": float(res.min_separation[j]),
                    "collided": bool(res.collided[j])})
    return out


def disc_field_grid(field, n: int = 90, r_min: float = 0.03):
    """The field on a Cartesian grid of the unit disc, in disc coordinates.

    Returns
    -------
    dict
        ``x``, ``y`` (1-D grid), ``U``, ``V`` (planar velocity, NaN outside
        the punctured disc and on branch lines), ``phi`` (the field's Lyapunov
        function, NaN where none).
    """
    from agv_graph_control.ygraph.homeomorphism import F

    # An even count keeps grid points off the axes, i.e. off the branch lines at 0 and pi.
    g = np.linspace(-0.995, 0.995, 2 * (n // 2))
    X, Y = np.meshgrid(g, g)
    r = np.hypot(X, Y)
    th = np.mod(np.arctan2(Y, X), 2 * math.pi)
    inside = (r <= 0.995) & (r >= r_min)
    rr = np.where(inside, r, 0.5)
    rdot, thdot = geo.disc_velocity(field, rr, th)
    U, V = geo.cartesian_velocity(rr, th, rdot, thdot)
    phi = np.asarray(field.lyapunov(*F(rr, th)), dtype=float) * np.ones_like(rr)
    mask = ~inside
    return {"x": g, "y": g, "U": np.where(mask, np.nan, U), "V": np.where(mask, np.nan, V),
            "phi": np.where(mask, np.nan, phi)}


def fin_field_grid(field, edge: int, nearer: str, n: int = 9):
    """Field on one fin as (d far/dt, d near/dt) at points (far, near) with near < far.

    Returns
    -------
    far, near, dfar, dnear : ndarray (flattened grid inside the fin)
    """
    f = np.linspace(0.08, 0.96, n)
    s = np.linspace(0.03, 0.93, n)
    F_, S_ = np.meshgrid(f, s)
    keep = S_ < F_ - 0.04
    far, near = F_[keep], S_[keep]
    e = np.full(far.shape, edge, dtype=int)
    if nearer == "x":
        v = field.velocity(e, near, e, far)
        return far, near, np.asarray(v.db, float), np.asarray(v.da, float)
    v = field.velocity(e, far, e, near)
    return far, near, np.asarray(v.da, float), np.asarray(v.db, float)


def _is_hybrid(field) -> bool:
    """True for fields with a latched discrete mode (their own switching law)."""
    from agv_graph_control.ygraph.field import ConfigurationField

    return type(field).update_mode is not ConfigurationField.update_mode


def _draw_disc_frame(ax):
    th = np.linspace(0, 2 * math.pi, 361)
    ax.plot(np.cos(th), np.sin(th), color="black", lw=1.2)
    for n in range(6):
        w = np.linspace(n * math.pi / 3, (n + 1) * math.pi / 3, 30)
        ax.fill(np.r_[0, np.cos(w)], np.r_[0, np.sin(w)], color=CELL_COLORS[n], alpha=0.18, lw=0)
        c = n * math.pi / 3 + math.pi / 6
        ax.text(0.5 * math.cos(c + 0.28), 0.5 * math.sin(c + 0.28), geo.cell_names()[n], fontsize=9,
                color="#555555", ha="center", va="center")
    for bl in geo.branch_lines():
        c, s = math.cos(bl["angle"]), math.sin(bl["angle"])
        ax.plot([0, c], [0, s], color="#333333", lw=1.0)
    for th_d in geo.diagonal_angles():
        ax.plot([0, math.cos(th_d)], [0, math.sin(th_d)], "--", color="#777777", lw=0.7)
    for z in geo.zone_geometry(model="disc", label_radius=1.13):
        if z["kind"] == "point":
            ax.plot(z["X"], z["Y"], "o", ms=5, color="black", zorder=6)
        ax.text(*z["label_xy"], z["name"], ha="center", va="center", fontsize=8.5)
    ax.plot(0, 0, "o", ms=7, mfc="white", mec=COLLISION_COLOR, mew=1.5, zorder=7)
    ax.set_aspect("equal")
    ax.set_xlim(-1.25, 1.25)
    ax.set_ylim(-1.25, 1.25)
    ax.set_axis_off()


def plot_field(field, starts=None, duration: float = 24.0, title: str | None = None,
               orbits=None, max_marked_events: int = 12, numbered_orbits: int = 1, density: float = 1.3):
    """Draw a field on the disc D and on the six fins, with simulated orbits over it.

    Parameters
    ----------
    field : ConfigurationField
    starts : sequence of (ix, a, iy, b) or of strings ``"x=e1:0.5,y=e2:0.25"``, optional
        Orbit starts (default :data:`DEFAULT_STARTS`); empty for none.
    duration : float
        Simulated time of each orbit.
    title : str, optional
    orbits : list of dict, optional
        Orbits already computed by :func:`simulate_orbits` (then ``starts`` is ignored).
    max_marked_events : int
        Mark the first this-many docking events of each orbit.
    numbered_orbits : int
        Number the marked events (1, 2, ... in time order) of this many orbits,
        the first ones; the others' events get unnumbered stars.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig.agv_orbits`` holds the orbits drawn.
    """
    if orbits is None:
        if starts is None:
            starts = DEFAULT_STARTS
        starts = [parse_start(s) if isinstance(s, str) else tuple(s) for s in starts]
        orbits = simulate_orbits(field, starts, duration)
    fig = new_figure((14.0, 8.4))
    ax = fig.add_axes([0.04, 0.06, 0.56, 0.86])
    _draw_disc_frame(ax)
    grid = disc_field_grid(field)
    hybrid = _is_hybrid(field)
    # A hybrid field's Lyapunov function belongs to its current mode: no single picture of it.
    if not hybrid and np.any(np.isfinite(grid["phi"])):
        levels = np.linspace(0.0, 1.0, 11)
        cs = ax.contourf(grid["x"], grid["y"], grid["phi"], levels=levels, cmap="Greys", alpha=0.22,
                         zorder=0)
        cax = fig.add_axes([0.02, 0.3, 0.012, 0.4])
        cb = fig.colorbar(cs, cax=cax)
        cb.set_label("Lyapunov function Phi (shading)", fontsize=8)
        cb.ax.tick_params(labelsize=7)
    speed = np.hypot(grid["U"], grid["V"])
    with np.errstate(invalid="ignore", divide="ignore"):
        U, V = grid["U"] / speed, grid["V"] / speed  # directions only: speeds vary over decades
    ax.streamplot(grid["x"], grid["y"], U, V, density=density, color="#9a9a9a" if hybrid else "#6a6a6a",
                  linewidth=0.6, arrowsize=0.8, broken_streamlines=True, zorder=2)
    colors = ["C0", "C3", "C2", "C1", "C4", "C5", "C6"]
    for j, o in enumerate(orbits):
        c = colors[j % len(colors)]
        # The first orbit (the numbered one) is drawn on top of the others.
        ax.plot(o["X"], o["Y"], "-", color=c, lw=2.2 if j == 0 else 1.5, alpha=1.0 if j == 0 else 0.75,
                zorder=4.5 if j == 0 else 4)
        first = np.nonzero(np.isfinite(o["X"]))[0]
        start_on_fin = bool(o["fin"][0])
        if not start_on_fin:
            ax.plot(o["X"][0], o["Y"][0], "o", color=c, ms=7, mec="black", zorder=8)
        elif len(first):
            ax.plot(o["X"][first[0]], o["Y"][first[0]], ">", color=c, ms=7, mec="black", zorder=8)
        ax.plot(o["X"][-1], o["Y"][-1], "s", color=c, ms=6, mec="black", zorder=8)
        numbers: dict = {}
        for m, ((te, k), (ex, ey)) in enumerate(zip(o["events"], o["event_xy"])):
            if m >= max_marked_events:
                break
            ax.plot(ex, ey, "*", color=c, ms=10, mec="black", mew=0.5, zorder=9.5 if j == 0 else 9)
            numbers.setdefault(k, []).append(str(m + 1))
        if j < numbered_orbits:
            # Numbers sit inside the disc at the zone's angle (an arc's centre, a corner's own angle).
            for k, labels in numbers.items():
                ang = k * math.pi / 6
                rad = 0.87 - 0.09 * j
                ax.text(rad * math.cos(ang), rad * math.sin(ang), ",".join(labels), color=c, fontsize=8,
                        fontweight="bold", ha="center", va="center", zorder=10,
                        bbox={"fc": "white", "ec": c, "lw": 0.6, "pad": 0.25, "boxstyle": "round"})
    goal = getattr(field, "goal", None)
    if goal is not None and hasattr(goal, "r") and hasattr(goal, "theta"):
        gx, gy = geo.disc_point(goal.r, goal.theta)
        ax.plot(float(gx), float(gy), "X", ms=13, color="gold", mec="black", zorder=11)
        ax.text(float(gx), float(gy) - 0.08, "goal", ha="center", va="top", fontsize=9, zorder=11)
    ax.set_title(title or f"{getattr(field, 'name', 'field')} field on the disc D", fontsize=12)
    # The six fins, each in its (far, near) coordinates.
    attach = geo.fin_attachments()
    label_of = {round(bl["angle"], 9): bl["label"] for bl in geo.branch_lines()}
    for p, f in enumerate(attach):
        row, col = divmod(p, 2)
        fax = fig.add_axes([0.64 + col * 0.18, 0.71 - row * 0.305, 0.14, 0.2])
        tri = np.array([[0, 0], [1, 0], [1, 1], [0, 0]], dtype=float)
        color = EDGE_COLORS[f["edge"]]
        fax.fill(tri[:, 0], tri[:, 1], color=color, alpha=0.15, lw=0)
        fax.plot([0, 1, 1], [0, 0, 1], color="black", lw=0.8)
        fax.plot([0, 1], [0, 1], "--", color=COLLISION_COLOR, lw=1.2)
        far, near, dfar, dnear = fin_field_grid(field, f["edge"], f["nearer"])
        nrm = np.hypot(dfar, dnear)
        with np.errstate(invalid="ignore", divide="ignore"):
            fax.quiver(far, near, dfar / nrm, dnear / nrm, color="#555555", angles="xy", scale=14,
                       width=0.012, headwidth=3.5)
        for j, o in enumerate(orbits):
            on = o["fin"] & (o["ix"] == f["edge"]) & ((o["a"] < o["b"]) == (f["nearer"] == "x"))
            if np.any(on):
                fx = np.where(on, o["far"], np.nan)
                fy = np.where(on, o["near"], np.nan)
                fax.plot(fx, fy, "-", color=colors[j % len(colors)], lw=1.8)
                k0 = np.nonzero(on)[0][0]
                if k0 == 0:
                    fax.plot(fx[0], fy[0], "o", color=colors[j % len(colors)], ms=6, mec="black")
        other = "y" if f["nearer"] == "x" else "x"
        fax.set_title(f"fin{f['edge']}: |{f['nearer']}|<|{other}| on e{f['edge']}\n"
                      f"glued to D at {label_of[round(f['angle'], 9)]}", fontsize=8.5, color=color)
        fax.set_xlabel(f"|{other}| (far)", fontsize=7.5, labelpad=1)
        fax.set_ylabel(f"|{f['nearer']}| (near)", fontsize=7.5, labelpad=1)
        fax.set_xlim(-0.03, 1.03)
        fax.set_ylim(-0.03, 1.03)
        fax.set_aspect("equal")
        fax.tick_params(labelsize=6.5, length=2)
    if hybrid:
        fig.text(0.5, 0.045, "Hybrid field: the grey directions are those of each point's initial mode; "
                 "the orbits switch modes as they go.", fontsize=8.5, ha="center", color="#444444")
    fig.text(0.5, 0.01, "Grey: the field's direction (disc: streamlines; fins: arrows in (far, near) coordinates). "
             "Coloured: simulated orbits (dot: start, square: end; star: where a docking zone is touched; "
             "numbers: order of touching, at the zone).\n"
             "Dashed red: collisions.", fontsize=8.5, ha="center")
    fig.agv_orbits = orbits
    return fig
