"""Brent's method for a scalar root, as SciPy's ``brentq`` computes it.

The same iteration as SciPy's C implementation (Brent 1973: inverse quadratic interpolation,
secant or bisection at each step, in that order of preference), written out so that the
commands that need one root (``critical-speed``) do not import ``scipy.optimize`` at
start-up; the iterates, and so the root, are the same to the last bit.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable

__all__ = ["brent_root"]


def brent_root(
    f: Callable[[float], float],
    a: float,
    b: float,
    xtol: float = 2e-12,
    rtol: float = 8.881784197001252e-16,
    maxiter: int = 100,
) -> float:
    """A root of f in [a, b], where f(a) and f(b) differ in sign.

    Parameters
    ----------
    f : callable
        A continuous function of one float.
    a, b : float
        The bracket.
    xtol, rtol : float
        The root is within ``xtol + rtol |x|`` of the returned x.
    maxiter : int
        Iterations at most.

    Raises
    ------
    ValueError
        f(a) and f(b) have the same sign.

    Examples
    --------
    >>> round(brent_root(lambda x: x * x - 2.0, 0.0, 2.0), 12)
    1.414213562373
    """
    xpre, xcur = float(a), float(b)
    xblk = fblk = spre = scur = 0.0
    fpre, fcur = float(f(xpre)), float(f(xcur))
    if fpre == 0:
        return xpre
    if fcur == 0:
        return xcur
    if math.copysign(1.0, fpre) == math.copysign(1.0, fcur):
        raise ValueError("f(a) and f(b) must have different signs")
    for _ in range(maxiter):
        if fpre != 0 and fcur != 0 and math.copysign(1.0, fpre) != math.copysign(1.0, fcur):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            stry = _trial_step(xpre, xcur, xblk, fpre, fcur, fblk)
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                spre, scur = scur, stry  # a good short step
            else:
                spre = scur = sbis  # bisect
        else:
            spre = scur = sbis  # bisect
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0 else -delta)
        fcur = float(f(xcur))
    return xcur


def _trial_step(xpre, xcur, xblk, fpre, fcur, fblk) -> float:
    """Brent's interpolated step, inf where its differences vanish (values of 1e-300 and
    less: a mass of 1e150), so that the caller bisects."""
    with contextlib.suppress(ZeroDivisionError):
        if xpre == xblk:
            return -fcur * (xcur - xpre) / (fcur - fpre)  # interpolate
        dpre = (fpre - fcur) / (xpre - xcur)  # extrapolate
        dblk = (fblk - fcur) / (xblk - xcur)
        return -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
    return math.inf
