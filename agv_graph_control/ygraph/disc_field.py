"""Fields given in the disc model, pushed forward through F onto the unfinned part D.

A disc field is (rdot, thetadot) = V(r, theta) on the punctured unit disc; its
push-forward (MATH.md section 3) is a field on D. Fields that also act on the
fins (where F is not defined) combine a disc field with a fin rule.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .configuration import is_fin
from .field import ConfigurationField, FieldValue
from .homeomorphism import F_inverse
from .pushforward import push_forward

if TYPE_CHECKING:
    from typing import Callable

    from numpy.typing import ArrayLike


class DiscField(ConfigurationField):
    """The push-forward of a disc field through F.

    Parameters
    ----------
    rate : callable
        ``rate(r, theta) -> (rdot, thetadot)``, vectorized.
    fin_rate : callable, optional
        ``fin_rate(ix, a, iy, b, side) -> (da, db)`` on the fins; by default the
        AGV nearer to v0 moves towards v0 at the speed of the other's distance (as
        the circulating flow does), which leaves every fin in time < 1.
    name : str
        Name for logs.
    """

    def __init__(self, rate: Callable, fin_rate: Callable | None = None, name: str = "disc field"):
        super().__init__()
        self.rate = rate
        self.fin_rate = fin_rate
        self.name = name

    def evaluate(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, side: ArrayLike,
                 mode: ArrayLike) -> FieldValue:
        ix, a, iy, b, side = np.broadcast_arrays(np.asarray(ix), np.asarray(a, float), np.asarray(iy),
                                                 np.asarray(b, float), np.asarray(side))
        fin = is_fin(ix, iy)
        ac = np.clip(a, 0.0, 1.0)
        bc = np.clip(b, 0.0, 1.0)
        # F^-1 is evaluated off the fins only; the fin rows get a harmless D value first.
        r, theta = F_inverse(np.where(fin, 1, ix), ac, np.where(fin, 2, iy), np.where(fin, np.maximum(bc, 1e-9), bc))
        rdot, thetadot = self.rate(r, theta)
        da, db, ex, ey = push_forward(ix, a, iy, b, rdot, thetadot, side=side, normalized=True)
        if np.any(fin):
            if self.fin_rate is None:
                fa = np.where(side < 0, -b, a * (1.0 - a))
                fb = np.where(side < 0, b * (1.0 - b), -a)
            else:
                fa, fb = self.fin_rate(ix, a, iy, b, side)
            da = np.where(fin, fa, da)
            db = np.where(fin, fb, db)
            ex = np.where(fin, 0, ex)
            ey = np.where(fin, 0, ey)
        return FieldValue(da, db, ex, ey)
