"""Exact solutions the SPH engines are judged against.

* :func:`riemann`, :func:`star_state`, :func:`sod_periodic`: the ideal-gas
  Riemann problem (Toro 2009, ch. 4) and the periodic Sod tube of
  ``cases.md`` (modules `riemann`, `star`, with their argument checks in
  `inputs`).
* :func:`sedov`, :func:`sedov_xi0`, :func:`sedov_alpha`: the Sedov-Taylor
  blast wave in 1, 2 and 3 dimensions.

Reference numbers: Toro (2009), ch. 4 (Riemann) and Kamm & Timmes (2007)
(Sedov), checked against tables computed with mpmath.
"""

from jaxsph.analytic.riemann import riemann, sod_periodic
from jaxsph.analytic.sedov import sedov, sedov_alpha, sedov_xi0
from jaxsph.analytic.star import star_state

__all__ = ["riemann", "sedov", "sedov_alpha", "sedov_xi0", "sod_periodic", "star_state"]
