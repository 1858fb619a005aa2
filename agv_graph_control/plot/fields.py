"""The fields the pictures draw, built from their command-line names (no matplotlib here)."""

from __future__ import annotations

#: Field kinds of ``agv plot field KIND [ARGUMENT]``.
FIELD_KINDS = ("circulating", "pattern", "navigate")


def make_field(kind: str, argument: str | None, dwell: float = 0.5):
    """The field named on the command line, and a title for its picture.

    Parameters
    ----------
    kind : str
        ``circulating``, ``pattern`` (argument: a monotone word) or ``navigate``
        (argument: a goal ``x=EDGE:DIST,y=EDGE:DIST``).
    argument : str or None
        The word or goal.
    dwell : float
        Dwell per letter of a pattern (what the supervisor's ``pattern`` mode runs).

    Returns
    -------
    (ConfigurationField, str)

    Raises
    ------
    ValueError
        For an unknown kind or a missing or bad word or goal (the message says which).
    """
    if kind == "circulating":
        if argument is not None:
            raise ValueError(f"'circulating' takes no argument, got {argument!r}")
        from agv_graph_control.ygraph.circulating_flow import CirculatingFlow

        return CirculatingFlow(), "circulating flow"
    if kind == "navigate":
        if not argument:
            raise ValueError("'navigate' needs a goal, e.g. agv plot field navigate x=e1:0.6,y=e3:0.3")
        from agv_graph_control.ygraph.navigation import NavigationField

        f = NavigationField.from_string(argument)
        return f, f"navigation field to {f.goal}"
    if kind == "pattern":
        if not argument:
            raise ValueError("'pattern' needs a word of docking symbols, e.g. agv plot field pattern '(x1)(y2)(x3)'")
        from agv_graph_control.patterns.pattern_field import PatternField

        f = PatternField(argument, dwell=dwell)
        return f, f"pattern field of the word {f.text} (dwell {dwell:g})"
    raise ValueError(f"unknown field kind {kind!r}; expected one of {', '.join(FIELD_KINDS)}")
