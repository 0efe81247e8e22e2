"""langwidere: muscle-driven facial animation on hierarchical B-spline heads, baked to OpenUSD.

The numerical core (:mod:`lw_usd.hbspline`, :mod:`lw_usd.muscles`, :mod:`lw_usd.face`,
:mod:`lw_usd.anim`) never imports ``pxr``; :mod:`lw_usd.usd` is the only adapter that does,
and importing it registers the langwidere schema plugin with USD.
"""

import os

__version__ = "0.1.0"

__all__ = ["MAX_FRAMES", "__version__", "kernels_turned_off"]

#: Most frames one performance (``lw anim``) or shot (``lw bake``) may have: 11.6 hours at
#: 24 fps; 100,000 frames compile in ~13 s to a 130 MB layer and, for the default head, bake
#: to 44 GB of points.
#: More is a typo (``--duration 1e7``, ``--frames 0:99999999``), or a take to split.
MAX_FRAMES = 1_000_000


def kernels_turned_off() -> bool:
    """Whether ``LW_KERNELS`` (``off``, ``0``, ``no`` or ``false``) asks for the numpy paths
    where the compiled kernels are built (they give the same bits)."""
    return os.environ.get("LW_KERNELS", "").strip().lower() in ("0", "off", "no", "false")
