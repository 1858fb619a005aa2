"""One live pair of AGVs over a pure field: the held mode (the live layer of a `ConfigurationField`).

A `~agv_graph_control.ygraph.field.ConfigurationField` is pure: its velocity, switching law and
Lyapunov function are functions of a batch of configurations *and* their modes. A live system
(the supervisor's controller, a sampled loop) has one pair and one latched mode, which
`LiveField` holds::

    live = LiveField(PatternField("(x1)(y2)(x3y2)", dwell=2.0))
    every tick:  live.observe(t, ix, a, iy, b)        # latch the mode from the measured pose
                 v = live.velocity(ix, a, iy, b)      # FieldValue(da, db, exit_x, exit_y)
    a new word:  live.switch(PatternField("(x1y2)(x2y1)", dwell=2.0))

`switch` is the one way a live system changes its field (a new word, a new goal, a new dwell):
the next `observe` chooses the mode afresh from wherever the AGVs are (or, with
``keep_mode=True``, keeps the latched mode, for a field of the same word).

The blocking-zone controller (`agv_graph_control.control.blocking_zones.BlockingZoneController`)
is a live controller of its own with the same methods (`observe`, `velocity`, `mode`, `reset`,
`lyapunov`), so `agv_graph_control.control.modes.YFieldController` drives either.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from agv_graph_control.ygraph.configuration import normalize

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from agv_graph_control.ygraph.field import ConfigurationField, FieldValue


class LiveField:
    """The latched mode of one live pair driven by a pure field.

    Parameters
    ----------
    field : ConfigurationField
        The pure field (any shape of configuration; the live pair is one configuration,
        scalars or arrays of one shape).
    """

    def __init__(self, field: ConfigurationField):
        self.field = field
        self._mode = None

    @property
    def mode(self) -> np.ndarray | None:
        """The mode held (None before the first :meth:`observe`, after :meth:`reset` and :meth:`switch`)."""
        return self._mode

    def reset(self) -> None:
        """Forget the held mode: the next :meth:`observe` starts in the field's initial mode."""
        self._mode = None

    def switch(self, field: ConfigurationField, keep_mode: bool = False) -> None:
        """Drive with ``field`` from now on; the held mode is forgotten unless ``keep_mode``."""
        self.field = field
        if not keep_mode:
            self._mode = None

    def observe(self, t: float, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, *,
                normalized: bool = False) -> None:
        """Latch the mode from the configuration observed at time ``t`` (seconds, non-decreasing).

        ``normalized``: the configuration is already `normalize`-d arrays of one shape (the
        controller's step normalizes once and passes them down).
        """
        if not normalized:
            ix, a, iy, b = normalize(ix, a, iy, b)
        held = self._mode
        if held is None or np.shape(held) != np.shape(a):
            self._mode = self.field._initial_mode_normalized(ix, a, iy, b)
        else:
            self._mode = self.field._update_mode_normalized(t, held, ix, a, iy, b)

    def velocity(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, side: ArrayLike | None = None, *,
                 normalized: bool = False) -> FieldValue:
        """The field's velocity in the held mode (broadcast to the configurations' shape; the
        initial mode before any :meth:`observe`)."""
        if not normalized:
            ix, a, iy, b = normalize(ix, a, iy, b)
        held = self._mode
        if held is None or np.shape(held) not in ((), np.shape(a)):
            mode = self.field._initial_mode_normalized(ix, a, iy, b)
        else:
            mode = np.broadcast_to(held, np.shape(a))
        return self.field.velocity(ix, a, iy, b, side, mode, normalized=True)

    def lyapunov(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> np.ndarray:
        """The field's Lyapunov function in the held mode."""
        return self.field.lyapunov(ix, a, iy, b, self._mode)
