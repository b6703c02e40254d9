"""The matplotlib import every picture goes through.

Matplotlib is an optional dependency (the ``plot`` extra). It is imported on the first picture,
with the non-interactive ``Agg`` backend unless the caller already chose one (importing pyplot
first, in a notebook for instance, keeps that backend).
"""

from __future__ import annotations

import sys


def pyplot():
    """``matplotlib.pyplot``, on ``Agg`` unless pyplot was already imported."""
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
