"""The reduced (column) form of Eq. 14, solver ``newton``: one free-surface height per column segment.

``solver.py`` (the step: columns, heights, refill), ``columns.py`` (the column segments of
the open cells and the refill of their material), ``interior_point.py`` (the heights: an
interior-point method on the slope cones) and ``band_cholesky.py`` (its linear algebra).
"""
