"""``interior_point`` with its rules' constants read from an array, and a trace of each iteration: the trials of
``replay_solves.py`` without a compile a variant.

``knobs`` (float64, made by ``knobs(name=value, ...)``; ``KNOBS`` has the names and the values of main at d6a4375):
the recentring's trial threshold and size, the step's fraction to the boundary, sigma's power and floor; ``mode`` 2
recentres only the cones at segments whose residual exceeds ``local`` tolerances (by ``local_move``); ``recentre_any``
1 recentres every warm start at once, 2 those off by more than ``spare`` tolerances; ``gap_mode`` 0 takes the gap
curvature from F_s' (main's rule), 1 from the whole residual (the new rule), 2 never; ``smoothing`` the kinks'
rounding; ``correctors`` (at most, tried while the step is below ``below``), ``reach`` and ``beta`` Gondzio's
centrality correctors (``interior_point._centrality_u``).  ``trace`` (rows, 12) receives per iteration:
(affine step, step taken, mu, mass balance, slope excess, friction gap, the limiting cone's segment, 1 where its slack
(0 its dual) limited, the worst-balanced segment, sigma, 0, 0).
"""
import math

import numba
import numpy as np

from granlab.solvers.reduced.interior_point import (
    GAP_CURVATURE, LAM, MAX_MOVE, OUT, REGULARISATION, S0, SMOOTHING, STALL, START, Z0, DS, DZ, LIMIT, _advance,
    _assign, _assign3, _carve, _cell_rows, _complementarity, _cone_limit, _constraints, _corrector_rc, _direction,
    _factor_shape, _finite, _flux, _linearise, _make_plan, _neighbour_masks, _plan_parts, _scratch_size, _take_lam, _zero3, measure,
    settle)
from granlab.solvers.reduced.band_cholesky import TILE, band_cholesky
from granlab.solvers.reduced.interior_point import _centrality_u, _cone_terms, _cell_sums, _within_span, D_ROWS, MA, MB, WV

KNOBS = dict(recentre_below=0.2, recentre=0.1, to_boundary=0.99, sigma_power=3.0, sigma_floor=1e-3, mode=0.0,
             mu_from_warm=0.0, recentre_any=0.0, spare=0.0, gap_mode=0.0, smoothing=1.0, local=0.0, local_move=0.1, correctors=0.0, reach=0.2, beta=10.0, below=0.999, corr_stall=1e9)


def knobs(**kw):
    d = dict(KNOBS)
    d.update(kw)
    return np.array(list(d.values()), dtype=float)


@numba.njit(cache=True, error_model="numpy")
def _linearise_k(gap_mode, h, K, js, jA, jB, jq, pos, ptr, lo, width, cells, rank, rows, mass, gamma, eps, curv, rd, D, Lf, ent,
               diag, bridge_above, y, kty, U, A):
    """Everything a Newton step needs at (h, s, z), and the stopping test there.

    The residuals ``rd = F'(h) - sum G^T z_1`` (F's kinks rounded over ``eps``; ``F''`` in
    curv) and ``rp = s - (gamma, G h)``; each cone's Nesterov-Todd scaling ``(w, eta)``
    (``W = eta [[w0, w1^T], [w1, I + w1 w1^T / (1 + w0)]]``, w0^2 - |w1|^2 = 1) and
    ``lam = W z``; the Newton matrix ``F'' + sum G^T [W^-2]_11 G`` into ``L``, where
    ``[W^-2]_11 = (I + 2 w1 w1^T) / eta^2``, at the flat places ``ent`` and ``diag``
    (``_entries``); ``vr = W^-1 rp``, which both of the iteration's directions use (the
    cones' in ``D``, rows ``RP``, ``VR``, ``SC``, ``LAM``).

    Three loops over the cones: the slopes gathered from the heights into ``U``, the
    cones' arithmetic (``_cone_terms``, vectorised), and the scatter of its results into
    the segments' sums and the matrix (``jA``, ``jB``, ``ent``: ``_cone_indices``); the
    segments' sums over their cells (``_cell_sums`` on the layout ``cells``, ``rank``,
    ``rows``, ``mass`` of ``_cell_rows``, ``A`` (4, S) its scratch: vectorised across the
    segments, each sum in its cells' order), then one loop over the segments.

    The stopping test rides along: the flux of every constraint into ``y`` (``-z_1``
    where its cone is active, else zero, as ``_flux``; ``y``'s quadrants without a
    constraint must hold zeros) and ``measure``'s mass balance, slope excess and friction
    gap of (h, y), ``kty`` (S) its scratch: the same quantities, measured in these passes
    rather than in three more.  Returns (the mean of s . z, mass balance, slope excess,
    friction gap), the last three infinite if any height or flux is not finite.
    """
    for i in range(Lf.shape[0]):
        Lf[i] = 0.0
    S = h.shape[0]
    m = js.shape[0]
    for i in range(S):
        rd[i] = 0.0
        kty[i] = 0.0
    for j in range(m):
        t = js[j]
        U[0, j] = h[t] - h[jA[j]]
        U[1, j] = h[t] - h[jB[j]]
    mu = _cone_terms(U, K, gamma, D)
    finite = True
    top = 0.0
    gap = 0.0
    for j in range(m):
        t = js[j]
        a = jA[j]
        b = jB[j]
        y0 = D[OUT + 0, j]
        y1 = D[OUT + 1, j]
        y[t, jq[j], 0] = y0
        y[t, jq[j], 1] = y1
        finite = finite and math.isfinite(y0) and math.isfinite(y1)
        cx = y0 * K[MA, j]
        cy = y1 * K[MB, j]
        kty[t] += cx + cy
        kty[a] -= cx
        kty[b] -= cy
        top = max(top, D[OUT + 7, j])  # |g|^2 (_cone_terms)
        gap = max(gap, D[OUT + 8, j])
        fx = D[OUT + 2, j]
        fy = D[OUT + 3, j]
        rd[t] += fx + fy
        rd[a] -= fx
        rd[b] -= fy
        mxx = D[OUT + 4, j]
        myy = D[OUT + 5, j]
        mxy = D[OUT + 6, j]
        Lf[ent[j, 0]] += mxx + 2.0 * mxy + myy
        Lf[ent[j, 1]] += mxx
        Lf[ent[j, 3]] -= mxx + mxy
        Lf[ent[j, 2]] += myy
        Lf[ent[j, 4]] -= mxy + myy
        Lf[ent[j, 5]] += mxy
    for r in range(S):
        A[3, r] = h[rank[r]]
    _cell_sums(cells, rows, A[3], eps, A[0], A[1], A[2])
    stat = 0.0
    for r in range(S):
        i = rank[r]
        hi = h[i]
        finite = finite and math.isfinite(hi)
        d = A[1, r]
        g = A[0, r] - mass[r]
        curv[i] = d
        rd[i] += g
        stat = max(stat, abs(A[2, r] - mass[r] + kty[i]))
        gg = g if gap_mode == 0.0 else rd[i]
        if gap_mode != 2.0 and d < GAP_CURVATURE and abs(gg) > bridge_above and _within_span(ptr, lo, width, i, hi):
            # h sits in a gap between its window's cells (their unit intervals need not meet), where F_s is flat:
            # the Newton matrix takes the curvature whose step alone would carry h across the gap to the kink its
            # residual points to (just past it, into the rounding), so that h leaves the gap there instead of
            # jumping across it or crawling (g, the residual without the flux, is F_s' itself)
            below = -math.inf  # the nearest kink below h (a cell's top) and above it (a cell's bottom)
            above = math.inf
            for k in range(ptr[i], ptr[i + 1]):
                if below < lo[k] + width[k] <= hi:
                    below = lo[k] + width[k]
                if hi <= lo[k] < above:
                    above = lo[k]
            reach = (hi - below if gg > 0.0 else above - hi) + eps
            d = max(d, abs(gg) / reach)
        Lf[diag[pos[i]]] += d + REGULARISATION
    for i in range(S, diag.shape[0]):
        Lf[diag[i]] += 1.0  # the padding of the last tile
    mu /= max(m, 1)
    if not finite:
        return mu, math.inf, math.inf, math.inf
    return mu, stat, max(math.sqrt(top) - gamma, 0.0), gap



@numba.njit(cache=True)
def interior_point(h, y, ptr, lo, width, vol, fill, nbr, gamma, tol_mass, tol_slope, max_iterations, out, cones,
                   order, scratch, kn, trace):
    recentre_below = kn[0]
    recentre = kn[1]
    to_boundary = kn[2]
    sigma_power = kn[3]
    sigma_floor = kn[4]
    S = h.shape[0]
    tol_gap = tol_mass * tol_slope
    h_start = h.copy()
    y_start = y.copy()
    planned = order[0] > 0
    if planned:
        js, ja, jb, jq = _plan_parts(order, S, order[1])[:4]
    else:
        js, ja, jb, jq = _constraints(nbr)
    m = js.shape[0]
    linked = np.zeros(S, np.bool_)
    for j in range(m):
        linked[js[j]] = True
        if ja[j] >= 0:
            linked[ja[j]] = True
        if jb[j] >= 0:
            linked[jb[j]] = True
    for i in range(S):
        if not linked[i]:
            h[i] = settle(ptr, lo, width, vol, fill, i, h[i])
    stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
    it = 0
    converged = stat <= tol_mass and top <= tol_slope and gap <= tol_gap
    if not converged and m == 0:
        _zero3(y)
        stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
        converged = stat <= tol_mass and top <= tol_slope and gap <= tol_gap
    if not converged and m > 0:
        if not planned:
            _make_plan(order, nbr, js, ja, jb, jq)
        P = order[2]
        nrows, ncols = _factor_shape(order, S)
        need = _scratch_size(S, m, nrows * ncols, ptr[S])
        order[3] = need
        K, D, E, Ea, u, _u2, U, L, Lf, inv, rhs, curv, rd, kty, dh, _dh2, A, C, M = _carve(
            scratch if scratch.shape[0] >= need else np.empty(need), S, m, nrows, ncols, ptr[S])
        js, ja, jb, jq, pos, first, ent, diag, jA, jB, pjs, pjA, pjB = _plan_parts(order, S, m)
        _neighbour_masks(ja, jb, K)
        nil = np.empty(0, np.int64)  # the dissection's arrays, unused on the band's path
        cells, rank, rows, mass = _cell_rows(ptr, lo, width, vol, fill, C, M)
        mu = 0.0
        for j in range(m):
            t = js[j]
            a = ja[j]
            b = jb[j]
            ux = h[t] - h[a] if a >= 0 else 0.0
            uy = h[t] - h[b] if b >= 0 else 0.0
            fx = y[t, jq[j], 0] if a >= 0 else 0.0
            fy = y[t, jq[j], 1] if b >= 0 else 0.0
            K[S0, j] = max(gamma, math.sqrt(ux * ux + uy * uy)) + START * gamma
            K[S0 + 1, j] = ux
            K[S0 + 2, j] = uy
            K[Z0, j] = START + math.sqrt(fx * fx + fy * fy)
            K[Z0 + 1, j] = -fx
            K[Z0 + 2, j] = -fy
            mu += K[S0, j] * K[Z0, j] + K[S0 + 1, j] * K[Z0 + 1, j] + K[S0 + 2, j] * K[Z0 + 2, j]
        warm = False
        if cones.shape[0] == m:
            inside = True
            for j in range(m):
                inside = inside and cones[j, 0] ** 2 > cones[j, 1] ** 2 + cones[j, 2] ** 2 and cones[j, 0] > 0.0
                inside = inside and cones[j, 3] ** 2 > cones[j, 4] ** 2 + cones[j, 5] ** 2 and cones[j, 3] > 0.0
            if inside:
                warm = True
                mu = 0.0
                for j in range(m):
                    for r in range(3):
                        K[S0 + r, j] = cones[j, r]
                        K[Z0 + r, j] = cones[j, 3 + r]
                        mu += K[S0 + r, j] * K[Z0 + r, j]
        mu /= m
        if warm and (kn[7] == 1.0 or (kn[7] == 2.0 and stat > kn[8] * tol_mass)):
            # recentred at once, without the trial affine step
            mu = 0.0
            for j in range(m):
                K[S0, j] += recentre * START * gamma
                K[Z0, j] += recentre * START
                for r in range(3):
                    mu += K[S0 + r, j] * K[Z0 + r, j]
            mu /= m
            warm = False
        best = math.inf
        since = 0
        h_best = h.copy()
        y_best = y.copy()
        _zero3(y)
        while True:
            eps = min(max(kn[10] * math.sqrt(mu), 2.0 * tol_mass), 0.25)
            mu, stat, top, gap = _linearise_k(kn[9], h, K, js, jA, jB, jq, pos, ptr, lo, width, cells, rank, rows, mass, gamma,
                                            eps, curv, rd, D, Lf, ent, diag, tol_mass, y, kty, U, A)
            converged = stat <= tol_mass and top <= tol_slope and gap <= tol_gap
            if warm and it == 0 and kn[5] == 2.0 and not converged:
                # the cones at the segments whose residual is large moved along their axes, the others kept
                thr = kn[11] * tol_mass
                mu = 0.0
                moved = 0
                for j in range(m):
                    big = abs(rd[js[j]]) > thr or abs(rd[jA[j]]) > thr or abs(rd[jB[j]]) > thr
                    if big:
                        K[S0, j] += kn[12] * START * gamma
                        K[Z0, j] += kn[12] * START
                        moved += 1
                    for r in range(3):
                        mu += K[S0 + r, j] * K[Z0 + r, j]
                mu /= m
                trace[0, 11] = moved
                warm = False
                continue
            score = max(stat / tol_mass, top / tol_slope, gap / tol_gap)
            if it < trace.shape[0]:
                trace[it, 2] = mu
                trace[it, 3] = stat
                trace[it, 4] = top
                trace[it, 5] = gap
                worst = -1
                wv = -1.0
                for r in range(S):
                    v = abs(A[2, r] - mass[r] + kty[rank[r]])
                    if v > wv:
                        wv = v
                        worst = rank[r]
                trace[it, 8] = worst
            if score < best:
                best = score
                _assign(h_best, h)
                _assign3(y_best, y)
                since = 0
            else:
                since += 1
            if converged or it >= max_iterations:
                break
            factored = band_cholesky(L, P, first, inv)
            if not factored:
                _flux(js, jq, K, y)
                stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
                break
            _take_lam(u, D)
            step = _direction(pos, js, jA, jB, pjs, pjA, pjB, K, D, rd, L, P, first, inv, rhs, dh, u, Ea, U,
                              None, Lf, nil, nil, nil, nil, nil)
            if it < trace.shape[0]:
                trace[it, 0] = step
            if warm and it == 0 and step < recentre_below:
                mu = 0.0
                for j in range(m):
                    K[S0, j] += recentre * START * gamma
                    K[Z0, j] += recentre * START
                    for r in range(3):
                        mu += K[S0 + r, j] * K[Z0 + r, j]
                mu /= m
                warm = False
                it += 1
                continue
            mu_aff = _complementarity(K, Ea, step)
            sigma = (mu_aff / m / mu) ** sigma_power
            sigma = max(sigma, sigma_floor * tol_gap / mu)
            _corrector_rc(D, Ea, sigma * mu, u)
            full = _direction(pos, js, jA, jB, pjs, pjA, pjB, K, D, rd, L, P, first, inv, rhs, dh, u, E, U,
                              None, Lf, nil, nil, nil, nil, nil)
            tried = 0
            for _ in range(int(kn[13]) if since < kn[17] else 0):
                if full >= kn[16]:
                    break
                tried += 1
                at = min(1.0, full + kn[14])
                u2 = np.empty_like(u)
                _centrality_u(D, E, u, at, sigma * mu / kn[15], kn[15] * sigma * mu, u2)
                E2 = E.copy()
                dh2 = dh.copy()
                full2 = _direction(pos, js, jA, jB, pjs, pjA, pjB, K, D, rd, L, P, first, inv, rhs, dh2, u2, E2, U,
                              None, Lf, nil, nil, nil, nil, nil)
                if full2 < 1.01 * full:
                    break
                full = full2
                E[:, :] = E2
                dh[:] = dh2
                u[:, :] = u2
            step = to_boundary * full
            if it < trace.shape[0]:
                trace[it, 11] = tried
            if it < trace.shape[0]:
                jmin = 0
                for j in range(m):
                    if E[LIMIT, j] < E[LIMIT, jmin]:
                        jmin = j
                ls = _cone_limit(K[S0, jmin], K[S0 + 1, jmin], K[S0 + 2, jmin], E[DS, jmin], E[DS + 1, jmin],
                                 E[DS + 2, jmin])
                trace[it, 6] = js[jmin]
                trace[it, 7] = 1.0 if ls <= E[LIMIT, jmin] else 0.0
                trace[it, 9] = sigma
                trace[it, 10] = jmin
            reach = 0.0
            for i in range(S):
                reach = max(reach, abs(dh[i]))
            if step * reach > MAX_MOVE:
                step = MAX_MOVE / reach
            if since >= STALL:
                step *= 0.5 ** (1 + (since - STALL) % 4)
            if it < trace.shape[0]:
                trace[it, 1] = step
            for i in range(S):
                h[i] += step * dh[i]
            _advance(K, E, step)
            it += 1
        kept = np.empty((m, 6))
        for j in range(m):
            for r in range(3):
                kept[j, r] = K[S0 + r, j]
                kept[j, 3 + r] = K[Z0 + r, j]
        if not converged and best < max(stat / tol_mass, top / tol_slope, gap / tol_gap):
            _assign(h, h_best)
            _assign3(y, y_best)
            kept = np.empty((0, 6))
            stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
    else:
        kept = np.empty((0, 6))
    finite = _finite(h, y)
    for j in range(kept.shape[0]):
        for r in range(6):
            finite = finite and math.isfinite(kept[j, r])
    if not finite:
        _assign(h, h_start)
        _assign3(y, y_start)
        kept = np.empty((0, 6))
        stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
        converged = False
    out[0] = it
    out[1] = stat
    out[2] = top
    out[3] = 1.0 if converged else 0.0
    out[4] = gap
    return kept
