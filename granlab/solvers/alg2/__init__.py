"""The paper's 3-D form of Eq. 14, solver ``alg2``: an augmented Lagrangian on the narrow band of the surface.

``solver.py`` (the step and its stopping test), ``kernels.py`` (the numba loops of the
iteration), ``friction_set.py`` (the projection onto the friction set) and
``narrow_band.py`` (the cells a step may move).
"""
