"""Mixing measures of a species field: intensity of segregation, Lacey index, unreached volume, tau and bias.

All measures weigh a cell by its material (volume fraction ``fill``); ``c_i`` is the
concentration of species ``i`` (its share of a cell's material) and ``p_i`` its share of
all the material.

* **Variance** ``sigma^2 = sum_i sum_k f_k (c_ki - p_i)^2 / sum_k f_k`` over the cells:
  for a field of pure cells (every cell one species, as every pattern starts) it is
  ``sigma_0^2 = sum_i p_i (1 - p_i)``, the fully segregated value.
* **Intensity of segregation** (Danckwerts): ``sigma^2`` at the cell scale over its value
  in the initial state, so 1 at the start and 0 for a uniform mixture.
* **Lacey index** ``M = (sigma_0^2 - sigma_b^2) / (sigma_0^2 - sigma_R^2)`` with
  ``sigma_b^2`` the variance over samples of ``b x b x b`` cells (``[species] sample``,
  default 2: the sample scale is ``b`` cells, ``b h`` in length), each sample's
  concentration its species' volume over its material, samples weighted by their
  material.  The continuum has no finite particle count, so the random-mixture variance
  ``sigma_R^2`` is 0: ``M = 1 - sigma_b^2 / sigma_0^2``, 0 for segregated samples and 1 for
  a mixture uniform at the sample scale.
* **Unreached volume**: the volume of material no step has yet moved
  (:mod:`granlab.mixing.column_transport`).
* **tau and bias**: the fit ``I(t) = bias + (I_0 - bias) exp(-t / tau)`` of the intensity
  of segregation against revolutions from the first step that moved material, the time
  constant and asymptotic value by which Christov, Lueptow and Ottino compare the
  protocols of bi-axial spherical tumblers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np


def segregated_variance(totals: np.ndarray) -> float:
    """``sum_i p_i (1 - p_i)``: the variance of a field of pure cells with species totals ``totals``."""
    total = float(totals.sum())
    if total <= 0:
        return 0.0
    p = totals / total
    return float((p * (1.0 - p)).sum())


def variance(volume: np.ndarray, fill: np.ndarray) -> float:
    """The material-weighted variance of the concentrations of species volumes ``volume`` (count, n), fill (n,)."""
    return float(_variance(np.ascontiguousarray(volume, dtype=float), np.ascontiguousarray(fill, dtype=float)))


@numba.njit(cache=True)
def _variance(volume, fill):
    """``sum_i sum_k f_k (c_ki - p_i)^2 / F = sum_i (sum_k v_ki^2 / f_k) / F - p_i^2``, in one pass (no temporaries)."""
    count, n = volume.shape
    total = 0.0
    for k in range(n):
        if fill[k] > 0.0:
            total += fill[k]
    if total <= 0.0:
        return 0.0
    out = 0.0
    for i in range(count):
        square = 0.0
        mass = 0.0
        for k in range(n):
            f = fill[k]
            if f > 0.0:
                v = volume[i, k]
                square += v * v / f
                mass += v
        p = mass / total
        out += square / total - p * p
    return max(out, 0.0)


@numba.njit(cache=True)
def _block_sums(volume, fill, block, nblocks):
    """Each sample's species volumes (count, nblocks) and material (nblocks,): the cells' sums by ``block``, one pass."""
    count, n = volume.shape
    v = np.zeros((count, nblocks))
    f = np.zeros(nblocks)
    for k in range(n):
        b = block[k]
        f[b] += fill[k]
        for i in range(count):
            v[i, b] += volume[i, k]
    return v, f


@numba.njit(cache=True)
def _cell_and_sample_variance(volume, fill, block, nblocks):
    """``_variance(volume, fill)`` and the samples' sums ``_block_sums(volume, fill, block, nblocks)`` in one pass.

    The same sums in the same order as the two functions (so the same numbers): each
    species' sums over the cells run in the cells' order, the species side by side.
    Returns ``(variance, v, f)``.
    """
    count, n = volume.shape
    total = 0.0
    for k in range(n):
        if fill[k] > 0.0:
            total += fill[k]
    v = np.zeros((count, nblocks))
    f = np.zeros(nblocks)
    square = np.zeros(count)
    mass = np.zeros(count)
    for k in range(n):
        b = block[k]
        fk = fill[k]
        f[b] += fk
        if fk > 0.0:
            for i in range(count):
                x = volume[i, k]
                v[i, b] += x
                square[i] += x * x / fk
                mass[i] += x
        else:
            for i in range(count):
                v[i, b] += volume[i, k]
    out = 0.0
    if total > 0.0:
        for i in range(count):
            p = mass[i] / total
            out += square[i] / total - p * p
        out = max(out, 0.0)
    return out, v, f


#: the measures' partial sums form trees: each node sums this many of the level below (cells or samples at the bottom)
FAN = 8


def _tree_levels(n: int) -> np.ndarray:
    """Where each level of a tree of partial sums over ``n`` entries starts (bottom first, one root last; FAN a node)."""
    starts = [0]
    size = n
    while True:
        size = -(-size // FAN)
        starts.append(starts[-1] + size)
        if size <= 1:
            return np.array(starts, np.int64)


@numba.njit(cache=True)
def _tree_up(T, dirty, levels):
    """Recompute the dirty nodes above the bottom level of the tree ``T`` (nodes, terms) from their children, in order.

    A node of level ``l`` sums its ``FAN`` children of level ``l - 1`` (fewer at the end) in
    their order; a recomputed node marks its parent.  ``levels``: each level's first node,
    the last entry the node count.  Returns the root (its row of ``T``).
    """
    width = T.shape[1]
    for lv in range(1, levels.shape[0] - 1):
        below0, below1 = levels[lv - 1], levels[lv]
        for node in range(levels[lv], levels[lv + 1]):
            if not dirty[node]:
                continue
            dirty[node] = False
            if lv + 1 < levels.shape[0] - 1:
                dirty[levels[lv + 1] + (node - levels[lv]) // FAN] = True
            for w in range(width):
                T[node, w] = 0.0
            c0 = below0 + (node - levels[lv]) * FAN
            for c in range(c0, min(c0 + FAN, below1)):
                for w in range(width):
                    T[node, w] += T[c, w]
    return T[levels[levels.shape[0] - 2]]


@numba.njit(cache=True)
def _variance_of_root(root, count):
    """``sum_i (sum v_i^2 / f) / F - p_i^2`` from a tree's root (``sum v_i^2 / f``, ``sum v_i``, ``sum f``), as ``_variance``."""
    total = root[2 * count]
    if total <= 0.0:
        return 0.0
    out = 0.0
    for i in range(count):
        p = root[count + i] / total
        out += root[i] / total - p * p
    return max(out, 0.0)


@numba.njit(cache=True)
def _dirty_leaves(T, dirty, levels, fill, volume, count):
    """The dirty nodes of the bottom level of the tree ``T`` (``_tree_up``) summed afresh over their ``FAN`` members
    (each species' ``x^2 / f``, then its ``x``, then ``f``, over the members holding material: ``fill`` ``f``,
    species volumes ``volume[:, k]``); each marks its parent."""
    n = fill.shape[0]
    for node in range(levels[1]):
        if not dirty[node]:
            continue
        dirty[node] = False
        if levels.shape[0] > 2:
            dirty[levels[1] + node // FAN] = True
        for w in range(2 * count + 1):
            T[node, w] = 0.0
        for k in range(node * FAN, min((node + 1) * FAN, n)):
            f = fill[k]
            if f > 0.0:
                T[node, 2 * count] += f
                for i in range(count):
                    x = volume[i, k]
                    T[node, i] += x * x / f
                    T[node, count + i] += x


@numba.njit(cache=True)
def _changed_sums(volume, fill, last, block, b_ptr, b_cells, first, every, candidates, cells, c_dirty, c_levels, V,
                  F, samples, s_dirty, s_levels):
    """The cell-scale and sample-scale variances of ``volume``, ``fill``, recomputing only what changed since ``last``.

    ``last`` (n,): the fill of the previous call (updated here); a cell whose fill is as it
    was holds the species it held (the transports touch no other cell).  ``candidates``: the
    only cells whose fill may have changed (a step's changed cells, as its transport lists
    them), unless ``every``: then every cell is compared.  Two trees of partial
    sums kept between calls (:func:`_tree_up`), each node ``(sum v_i^2 / f, sum v_i, sum f)``
    over the entries with material: ``cells``, whose bottom nodes sum ``FAN`` cells each, and
    ``samples``, whose bottom nodes sum ``FAN`` samples each (a sample's species volumes ``V``
    (count, nblocks) and material ``F`` summed over its cells ``b_cells[b_ptr[b]:b_ptr[b +
    1]]`` in their order).  A node is recomputed from its members where one of them changed
    (``first``: all of them), never updated by differences, so the result is the state's
    alone.  Returns ``(cell-scale variance, sample-scale variance, species totals)``, the
    totals (count,) each species' volume over the cells holding material, the cells' tree's
    root.
    """
    count, n = volume.shape
    nblocks = F.shape[0]
    b_dirty = np.zeros(nblocks, np.bool_)
    every = first or every
    for q in range(n if every else candidates.shape[0]):
        k = q if every else candidates[q]
        if first or fill[k] != last[k]:
            c_dirty[k // FAN] = True
            b_dirty[block[k]] = True
            last[k] = fill[k]
    _dirty_leaves(cells, c_dirty, c_levels, fill, volume, count)
    for b in range(nblocks):
        if not b_dirty[b]:
            continue
        s_dirty[b // FAN] = True
        fb = 0.0
        for i in range(count):
            V[i, b] = 0.0
        for q in range(b_ptr[b], b_ptr[b + 1]):
            k = b_cells[q]
            fb += fill[k]
            for i in range(count):
                V[i, b] += volume[i, k]
        F[b] = fb
    _dirty_leaves(samples, s_dirty, s_levels, F, V, count)
    root = _tree_up(cells, c_dirty, c_levels)
    return (_variance_of_root(root, count), _variance_of_root(_tree_up(samples, s_dirty, s_levels), count),
            root[count:2 * count].copy())


def block_sums(a: np.ndarray, b: int) -> np.ndarray:
    """Sums of the last three axes of ``a`` over blocks of ``b`` cells a side (the last, partial block included)."""
    shape = a.shape[-3:]
    pad = [(0, 0)] * (a.ndim - 3) + [(0, (-n) % b) for n in shape]
    a = np.pad(a, pad)
    nz, ny, nx = a.shape[-3:]
    lead = a.shape[:-3]
    return a.reshape(*lead, nz // b, b, ny // b, b, nx // b, b).sum(axis=(-5, -3, -1))


def reflected_through_y_axis(volume: np.ndarray, index: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """A species field reflected through the grid's central y axis, ``(x, z) -> (-x, -z)``.

    ``volume`` is (species, open cells), the open cells being the cells ``index`` of a grid
    of ``shape``; a cell whose image is not open gets none.  Over half a revolution the
    stratified layer maps a half-full drum turned about y this way (``docs/mixing.md``,
    "The stratified layer"), so the share of the material by which a field differs from
    the earlier one reflected is the layer's error (:func:`share_off`).
    """
    count = volume.shape[0]
    full = np.zeros((count, int(np.prod(shape))))
    full[:, index] = volume
    return full.reshape((count,) + tuple(shape))[:, ::-1, :, ::-1].reshape(count, -1)[:, index]


def share_off(volume: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per open cell, the volume of material whose species differs between two fields (species, open cells) of the
    same material: half the summed absolute difference; ``share_off(...).sum() / volume.sum()`` is the share."""
    return np.abs(volume - reference).sum(axis=0) / 2


class MixingMeter:
    """The measures of one run's species field (open cells ``index`` of a grid of ``shape``)."""

    def __init__(self, shape, index: np.ndarray, sample: int, initial_volume: np.ndarray):
        self.shape = tuple(shape)
        self.index = index
        self.sample = int(sample)
        self.totals = initial_volume.sum(axis=1)
        self.sigma0 = segregated_variance(self.totals)
        self.initial = variance(initial_volume, initial_volume.sum(axis=0))
        k, j, i = np.unravel_index(index, self.shape)
        b = self.sample
        nb = [-(-n // b) for n in self.shape]
        block = (k // b * nb[1] + j // b) * nb[2] + i // b
        self._block = np.ascontiguousarray(np.unique(block, return_inverse=True)[1], dtype=np.int64)
        self._nblocks = int(self._block.max()) + 1 if index.size else 0
        self._sums = None  # the partial sums of measure_changed, made at its first call
        #: each species' volume (count,) at the last ``measure_changed``, from its partial sums (None before one)
        self.totals = None

    def grid(self, a: np.ndarray) -> np.ndarray:
        """Open-cell values (..., n_open) on the full grid (..., nz, ny, nx), zero outside."""
        out = np.zeros(a.shape[:-1] + (int(np.prod(self.shape)),))
        out[..., self.index] = a
        return out.reshape(a.shape[:-1] + self.shape)

    def intensity(self, volume: np.ndarray, fill: np.ndarray) -> float:
        """The intensity of segregation: the cell-scale variance over the initial state's (1 at the start)."""
        return variance(volume, fill) / self.initial if self.initial > 0 else 0.0

    def intensity_and_lacey(self, volume: np.ndarray, fill: np.ndarray) -> tuple[float, float]:
        """``(intensity(volume, fill), lacey(volume, fill))``, the same numbers from one pass over the cells."""
        if not (self.initial > 0 and self.sigma0 > 0):  # one of them trivial: no shared pass to gain
            return self.intensity(volume, fill), self.lacey(volume, fill)
        volume = np.ascontiguousarray(volume, dtype=float)
        fill = np.ascontiguousarray(fill, dtype=float)
        var, v, f = _cell_and_sample_variance(volume, fill, self._block, self._nblocks)
        return var / self.initial, 1.0 - float(_variance(v, f)) / self.sigma0

    def measure_changed(self, volume: np.ndarray, fill: np.ndarray,
                        candidates: np.ndarray | None = None) -> tuple[float, float]:
        """``intensity_and_lacey(volume, fill)`` from partial sums recomputed where the fill changed since the last call.

        For a run's steps: a cell whose fill a step leaves as it was keeps its species (the
        transports touch no other cell), so only the groups of cells and samples holding a
        changed cell are summed again (:func:`_changed_sums`); the same measures to round-off
        (a sum of the groups' sums in place of one running sum), and each species' volume in
        ``totals`` (the same sums' root: a cell with no material holds no species).
        ``candidates`` (open-cell indices): the only cells whose fill changed since the last
        call, where the caller knows them (the transports list a step's); without, every
        cell's fill is compared.
        """
        if not (self.initial > 0 and self.sigma0 > 0):
            self.totals = np.asarray(volume, dtype=float).sum(axis=1)
            return self.intensity_and_lacey(volume, fill)
        volume = np.ascontiguousarray(volume, dtype=float)
        fill = np.ascontiguousarray(fill, dtype=float)
        first = self._sums is None
        if first:
            count, n = volume.shape
            nb = self._nblocks
            b_ptr = np.zeros(nb + 1, np.int64)
            b_ptr[1:] = np.cumsum(np.bincount(self._block, minlength=nb))
            c_levels, s_levels = _tree_levels(n), _tree_levels(nb)
            self._sums = (np.zeros(n), b_ptr, np.argsort(self._block, kind="stable").astype(np.int64),  # samples' cells
                          np.zeros((c_levels[-1], 2 * count + 1)), np.zeros(c_levels[-1], np.bool_), c_levels,
                          np.zeros((count, nb)), np.zeros(nb), np.zeros((s_levels[-1], 2 * count + 1)),
                          np.zeros(s_levels[-1], np.bool_), s_levels)
        last, b_ptr, b_cells, *rest = self._sums
        every = candidates is None
        candidates = np.zeros(0, np.int64) if every else np.ascontiguousarray(candidates, dtype=np.int64)
        var, var_b, self.totals = _changed_sums(volume, fill, last, self._block, b_ptr, b_cells, first, every,
                                                candidates, *rest)
        return var / self.initial, 1.0 - var_b / self.sigma0

    def lacey(self, volume: np.ndarray, fill: np.ndarray) -> float:
        """The Lacey index at the sample scale (``sample`` cells a side)."""
        if self.sigma0 <= 0:
            return 1.0
        v, f = _block_sums(np.ascontiguousarray(volume, dtype=float), np.ascontiguousarray(fill, dtype=float),
                           self._block, self._nblocks)
        return 1.0 - float(_variance(v, f)) / self.sigma0


def fit_tau_bias(revolutions: np.ndarray, intensity: np.ndarray, moved: np.ndarray | None = None) -> tuple[float, float]:
    """``(tau, bias)`` of ``I = bias + (I_0 - bias) exp(-t / tau)`` fitted by least squares, t in revolutions.

    The fit starts at the first step that moved material (``moved > 0``; the whole series
    without ``moved``), ``t`` counted from there.  ``tau`` is in revolutions and ``bias`` in
    [0, 1]; NaN where too few steps moved (fewer than 4) or the curve does not fall.
    """
    from scipy.optimize import curve_fit

    t = np.asarray(revolutions, dtype=float)
    y = np.asarray(intensity, dtype=float)
    start = 0
    if moved is not None:
        flowing = np.flatnonzero(np.asarray(moved) > 0)
        if flowing.size == 0:
            return math.nan, math.nan
        start = max(int(flowing[0]) - 1, 0)
    t, y = t[start:] - t[start], y[start:]
    if t.size < 4 or not np.isfinite(y).all() or y[-1] >= y[0]:
        return math.nan, math.nan
    y0 = float(y[0])

    def model(t, tau, bias):
        return bias + (y0 - bias) * np.exp(-t / tau)

    guess_bias = float(min(max(y[-1], 0.0), 1.0))
    drop = y0 - guess_bias
    half = np.flatnonzero(y <= guess_bias + 0.37 * drop)
    guess_tau = float(t[half[0]]) if half.size and t[half[0]] > 0 else float(t[-1]) / 2 or 1.0
    try:
        (tau, bias), _ = curve_fit(model, t, y, p0=(max(guess_tau, 1e-3), guess_bias),
                                   bounds=([1e-6, 0.0], [np.inf, 1.0]), maxfev=20000)
    except (RuntimeError, ValueError):
        return math.nan, math.nan
    return float(tau), float(bias)


@dataclass
class MixingRecords:
    """Per-step mixing series (index 0 = the initial state), filled in by the run loop."""

    species_volume: np.ndarray  # (steps + 1, count), cell volumes
    segregation_intensity: np.ndarray
    lacey_index: np.ndarray
    unreached_volume: np.ndarray  # cell volumes
    pooled_volume: np.ndarray  # cell volumes routed through the pools (granlab.mixing.column_transport)

    @classmethod
    def empty(cls, n_steps: int, count: int) -> "MixingRecords":
        m = n_steps + 1
        return cls(np.zeros((m, count)), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m))

    def record(self, k: int, meter: MixingMeter, field, fill_open: np.ndarray, changed: bool) -> None:
        """The measures after step ``k``; a step that moved nothing repeats the last (at no cost)."""
        if k > 0 and not changed:
            for a in (self.species_volume, self.segregation_intensity, self.lacey_index, self.unreached_volume):
                a[k] = a[k - 1]
            return
        self.segregation_intensity[k], self.lacey_index[k] = meter.measure_changed(
            field.volume, fill_open, field.changed_cells if k > 0 else None)
        self.species_volume[k] = meter.totals  # summed with the measures' partial sums
        self.unreached_volume[k] = float(field.unreached.sum())
        self.pooled_volume[k] = field.pooled if k > 0 else 0.0


__all__ = ["segregated_variance", "variance", "block_sums", "reflected_through_y_axis", "share_off", "MixingMeter",
           "fit_tau_bias", "MixingRecords"]
