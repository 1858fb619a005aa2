"""Common interface of every field (and hybrid controller) on the configuration space."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple, TYPE_CHECKING

import numpy as np

from .configuration import normalize

if TYPE_CHECKING:
    from typing import Callable

    from numpy.typing import ArrayLike


class FieldValue(NamedTuple):
    """Intrinsic velocities of a field at configurations.

    Attributes
    ----------
    da, db : ndarray
        d|x|/dt and d|y|/dt; positive is away from v0.
    exit_x, exit_y : ndarray of int
        Where an AGV is at v0 and moves off it, the edge it leaves on; 0 elsewhere.
    """

    da: np.ndarray
    db: np.ndarray
    exit_x: np.ndarray
    exit_y: np.ndarray


class ConfigurationField(ABC):
    """A field, possibly hybrid, on the configuration space C of two AGVs on the Y-graph.

    The field is a pure function :meth:`evaluate` of the configuration, of the
    smooth piece ``side`` (+1: the |y| < |x| formula, -1: the |x| < |y| one; an
    integrator holds it fixed during a step) and of an integer discrete ``mode``
    (the latched state of a hybrid controller; always 0 for a plain field).

    Modes are explicit arrays so that a batch of independent runs can be
    simulated at once: :meth:`initial_mode` gives the mode to start in,
    :meth:`update_mode` the latched switching law, applied by the simulator after
    every accepted step and at every located :meth:`guard` zero. The field holds no
    state: a single live system (the ROS supervisor) holds its latched mode in
    `agv_graph_control.control.live_field.LiveField`.
    """

    #: Short name used in logs and CLI output.
    name = "field"

    @abstractmethod
    def evaluate(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, side: ArrayLike,
                 mode: ArrayLike) -> FieldValue:
        """Intrinsic velocities on one smooth piece.

        Parameters
        ----------
        ix, a, iy, b : ndarray
            Configurations; the indices are authoritative (0 at v0), the distances may
            lie slightly outside [0, 1] at Runge-Kutta stages.
        side : ndarray of int
            +1 for the formula of |y| < |x|, -1 for that of |x| < |y|.
        mode : ndarray of int
            The hybrid controller's latched mode (0 for a plain field).

        Returns
        -------
        FieldValue
        """

    def piece(self, ix: ArrayLike, iy: ArrayLike, side: ArrayLike,
              mode: ArrayLike) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """The field on one smooth piece, as a function (a, b) -> (da, db).

        The edges, the side of |x| = |y| and the mode are held fixed; the
        returned function must accept distances slightly outside [0, 1] (the
        Runge-Kutta stages of a step that an event will shorten). The default
        evaluates :meth:`evaluate`; fields override it with a faster closed form.
        """
        def rate(a, b):
            v = self.evaluate(ix, a, iy, b, side, mode)
            return v.da, v.db
        return rate

    def initial_mode(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> np.ndarray:
        """Discrete mode to start in (default 0)."""
        return np.zeros(np.broadcast(np.asarray(a), np.asarray(b)).shape, dtype=np.int64)

    def update_mode(self, t: float, mode: ArrayLike, ix: ArrayLike, a: ArrayLike, iy: ArrayLike,
                    b: ArrayLike) -> np.ndarray:
        """The latched switching law.

        Parameters
        ----------
        t : float or ndarray
            Time of the observation.
        mode : ndarray of int
            The modes held so far.
        ix, a, iy, b : ndarray
            The configurations observed.

        Returns
        -------
        ndarray of int
            The modes to hold from now on.
        """
        return mode

    def guard(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, mode: ArrayLike) -> np.ndarray | None:
        """Switching functions the integrator locates exactly.

        Parameters
        ----------
        ix, a, iy, b : ndarray
            Configurations.
        mode : ndarray of int
            Their modes.

        Returns
        -------
        ndarray of shape (..., m) or None
            Values whose sign changes are switching surfaces (then :meth:`update_mode`
            is applied at the located instant); None for a field without any.
        """
        return None

    def lyapunov(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                 mode: ArrayLike | None = None) -> np.ndarray:
        """The field's Lyapunov function (for its current goal), NaN where it has none."""
        return np.full(np.broadcast(np.asarray(a), np.asarray(b)).shape, np.nan)

    def default_side(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, mode: ArrayLike) -> np.ndarray:
        """The smooth piece a configuration is in; on |x| = |y|, the side the field moves it to."""
        return self._tie_side(*normalize(ix, a, iy, b), mode)

    def _tie_side(self, ix, a, iy, b, mode):
        # default_side at normalized configurations
        side = np.where(a > b, 1, -1)
        tie = a == b
        if np.any(tie):
            up = self._evaluate_normalized(ix, a, iy, b, np.ones_like(side), mode)
            lo = self._evaluate_normalized(ix, a, iy, b, -np.ones_like(side), mode)
            normal = (up.db - up.da) + (lo.db - lo.da)  # > 0: moves into |x| < |y|
            side = np.where(tie, np.where(normal > 0, -1, 1), side)
        return side

    # -- entry points at normalized configurations ------------------------------------------------
    # A live controller (control.modes.YFieldController) normalizes the measured configuration
    # once per control step and calls these with `normalize`-d arrays of one shape. Each gives
    # what the public method of the same name gives there (`normalize` is idempotent), without
    # normalizing again; the defaults call the public methods, and a field whose methods
    # normalize inside overrides the ones it needs.
    def _initial_mode_normalized(self, ix, a, iy, b):
        return self.initial_mode(ix, a, iy, b)

    def _update_mode_normalized(self, t, mode, ix, a, iy, b):
        return self.update_mode(t, mode, ix, a, iy, b)

    def _evaluate_normalized(self, ix, a, iy, b, side, mode):
        return self.evaluate(ix, a, iy, b, side, mode)

    def _default_side_normalized(self, ix, a, iy, b, mode):
        if type(self).default_side is ConfigurationField.default_side:
            return self._tie_side(ix, a, iy, b, mode)
        return self.default_side(ix, a, iy, b, mode)  # a field's own rule

    def velocity(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, side: ArrayLike | None = None,
                 mode: ArrayLike | None = None, *, normalized: bool = False) -> FieldValue:
        """Intrinsic velocities of a batch in ``mode`` (None: :meth:`initial_mode`); ``side`` None:
        :meth:`default_side`.

        ``normalized``: the configurations are already `normalize`-d arrays of one shape (a live
        controller's, normalized once per step): they are not normalized again.
        """
        if not normalized:
            ix, a, iy, b = normalize(ix, a, iy, b)
        if mode is None:
            mode = self._initial_mode_normalized(ix, a, iy, b)
        if side is None:
            side = self._default_side_normalized(ix, a, iy, b, mode)
        return self._evaluate_normalized(ix, a, iy, b, np.broadcast_to(side, a.shape),
                                         np.broadcast_to(mode, a.shape))
