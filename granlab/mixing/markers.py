"""Sub-cell species: a few Lagrangian markers in each cell, each a parcel of material with a place in its cell.

A cell's species would be one composition if it were stored per cell, and every partial
erosion or deposit would mix it: one cell of numerical diffusion each time the flowing
layer passes.  Markers keep the order of the material inside a cell instead.  Each open
cell holds up to ``capacity`` markers; marker ``m`` of cell ``j`` has

* ``parcel[j, m, :count]``: the volume of each species it holds (cell volumes), and
  ``parcel[j, m, count]``: how much of that material no step has moved yet (the
  unreached volume, ``granlab.mixing.measures``);
* ``offset[j, m]``: its place in the cell, from the cell's centre, in cells (3,),
  container frame.  Material at rest turns with the container, so a marker's place in the
  container frame never changes until a step moves it; its height in the cell under the
  current gravity is ``offset . up``.

A step erodes a cell from the top: the markers highest along ``up`` leave first (the
last of them split), and material laid down in a cell becomes new markers at the height
of the band it fills.  A cell that runs out of places merges its two markers nearest in
height (the only mixing below the cell scale, across at most the height between them).
A cell's species volumes are the sums over its markers (``cell_volumes``).

Memory: ``(count + 4) * 8`` bytes a marker place (56 bytes for 3 species), so
``capacity`` places per open cell: 56 MB per million places.
"""

from __future__ import annotations

import numba
import numpy as np

#: marker places per open cell
CAPACITY = 8


class Markers:
    """The markers of every open cell: ``parcel`` (n_open, capacity, count + 1), ``offset`` (n_open, capacity, 3), ``used``."""

    def __init__(self, parcel: np.ndarray, offset: np.ndarray, used: np.ndarray):
        self.parcel = parcel
        self.offset = offset
        self.used = used

    @classmethod
    def initial(cls, volume: np.ndarray, capacity: int = CAPACITY) -> "Markers":
        """One marker per cell with material, at the cell's centre: its species ``volume`` (count, n_open), all unreached."""
        count, n = volume.shape
        parcel = np.zeros((n, capacity, count + 1))
        parcel[:, 0, :count] = volume.T
        parcel[:, 0, count] = volume.sum(axis=0)
        used = (volume.sum(axis=0) > 0).astype(np.int64)
        return cls(parcel, np.zeros((n, capacity, 3)), used)

    @property
    def count(self) -> int:
        return self.parcel.shape[2] - 1

    @property
    def nbytes(self) -> int:
        return self.parcel.nbytes + self.offset.nbytes + self.used.nbytes

    def cell_volumes(self) -> tuple[np.ndarray, np.ndarray]:
        """Each cell's species volumes (count, n_open) and unreached volume (n_open,): sums over its markers."""
        total = self.parcel.sum(axis=1)  # unused places hold zeros
        return np.ascontiguousarray(total[:, :-1].T), np.ascontiguousarray(total[:, -1])


@numba.njit(cache=True)
def marker_heights(offset, used, j, up, out):
    """Heights along ``up`` of cell ``j``'s markers (cells, from the cell's centre) into ``out[:used[j]]``."""
    for m in range(used[j]):
        out[m] = offset[j, m, 0] * up[0] + offset[j, m, 1] * up[1] + offset[j, m, 2] * up[2]


@numba.njit(cache=True)
def remove_marker(parcel, offset, used, j, m):
    """Take marker ``m`` out of cell ``j`` (the last marker takes its place).

    Element by element: a slice would be an array view, counted in and out at every call.
    """
    last = used[j] - 1
    if m != last:
        for i in range(parcel.shape[2]):
            parcel[j, m, i] = parcel[j, last, i]
        for x in range(3):
            offset[j, m, x] = offset[j, last, x]
    for i in range(parcel.shape[2]):
        parcel[j, last, i] = 0.0
    for x in range(3):
        offset[j, last, x] = 0.0
    used[j] = last


@numba.njit(cache=True)
def merge_nearest(parcel, offset, used, j, up, heights):
    """Merge the two markers of cell ``j`` nearest in height into one (volume-weighted place): frees a place."""
    n = used[j]
    count = parcel.shape[2] - 1
    marker_heights(offset, used, j, up, heights)
    best = np.inf
    a = 0
    b = 1
    for p in range(n):
        for q in range(p + 1, n):
            d = abs(heights[p] - heights[q])
            if d < best:
                best = d
                a = p
                b = q
    va = 0.0
    vb = 0.0
    for i in range(count):
        va += parcel[j, a, i]
        vb += parcel[j, b, i]
    w = va + vb
    for x in range(3):
        if w > 0.0:
            offset[j, a, x] = (offset[j, a, x] * va + offset[j, b, x] * vb) / w
    for i in range(count + 1):
        parcel[j, a, i] += parcel[j, b, i]
    remove_marker(parcel, offset, used, j, b)


@numba.njit(cache=True)
def add_marker(parcel, offset, used, j, composition, rise, up, heights):
    """A new marker in cell ``j`` holding ``composition`` (count,), ``rise`` cells above the centre along ``up``.

    Nothing of it is unreached (it was moved).  A full cell merges its two markers nearest
    in height first.
    """
    count = parcel.shape[2] - 1
    if used[j] == parcel.shape[1]:
        merge_nearest(parcel, offset, used, j, up, heights)
    m = used[j]
    for i in range(count):
        parcel[j, m, i] = composition[i]
    parcel[j, m, count] = 0.0
    for x in range(3):
        offset[j, m, x] = rise * up[x]
    used[j] = m + 1


@numba.njit(cache=True)
def settle_cells(parcel, offset, used, cells, fill, volume, unreached):
    """Make each cell ``j`` of ``cells`` hold exactly ``fill[j]`` (its new fill): round-off scaled away, empties cleared.

    Stores each cell's species volumes ``volume[:, j]`` (count, n_open) and unreached
    volume ``unreached[j]``: its markers' sums, in their order.  One call settles a step's
    changed cells, the settling written out in its loop: a helper called for each cell
    would pass each array's reference in and out (an atomic count each), inlined or not.
    """
    count = parcel.shape[2] - 1
    sums = np.empty(count + 1)
    for c in range(cells.shape[0]):
        j = cells[c]
        target = fill[j]
        for i in range(count + 1):
            sums[i] = 0.0
        if target <= 0.0:  # emptied: every place cleared
            for m in range(used[j]):
                for i in range(count + 1):
                    parcel[j, m, i] = 0.0
                for x in range(3):
                    offset[j, m, x] = 0.0
            used[j] = 0
        else:
            m = 0
            while m < used[j]:  # drop markers left with nothing (a split's crumbs), clamp round-off negatives
                v = 0.0
                for i in range(count):
                    if parcel[j, m, i] < 0.0:
                        parcel[j, m, i] = 0.0
                    v += parcel[j, m, i]
                if v <= 0.0:
                    remove_marker(parcel, offset, used, j, m)
                else:
                    m += 1
            total = 0.0
            for m in range(used[j]):
                for i in range(count):
                    total += parcel[j, m, i]
            if total <= 0.0:  # round-off: a gain with nothing to lay down
                used[j] = 1
                for i in range(count + 1):
                    parcel[j, 0, i] = 0.0
                parcel[j, 0, 0] = target
                for x in range(3):
                    offset[j, 0, x] = 0.0
                sums[0] = target
            else:
                scale = target / total
                for m in range(used[j]):
                    for i in range(count + 1):
                        parcel[j, m, i] *= scale
                    v = 0.0
                    for i in range(count):
                        v += parcel[j, m, i]
                    if parcel[j, m, count] > v:
                        parcel[j, m, count] = v
                    for i in range(count + 1):
                        sums[i] += parcel[j, m, i]
        for i in range(count):
            volume[i, j] = sums[i]
        unreached[j] = sums[count]


__all__ = ["CAPACITY", "Markers", "marker_heights", "add_marker", "remove_marker", "merge_nearest", "settle_cells"]
