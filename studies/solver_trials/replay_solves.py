"""Captured solves (``capture_solves.py``) solved again by ``ipm_knobs.interior_point`` with chosen constants.

Usage:
    python studies/solver_trials/replay_solves.py CAPTURED.pkl [final|loose] [KEY=VALUE ...] [--from R] [--to R]
        [--trace] [--worst N]

Each solve is replayed as ``solver.solve_heights`` does (its warm cones, then, if it stops
short, a restart with cones of its own and four times the iterations); printed: the mean,
largest and distribution of the iterations, the restarts and failures, and with ``--trace``
the iterations of the ``--worst`` longest solves (affine and taken step, mu, the measures,
the segment of the cone that limited the step and the worst-balanced segment).
"""
import pickle
import sys
import warnings

import numpy as np

from ipm_knobs import interior_point, knobs  # noqa: E402  (run from this folder or with it on sys.path)

from granlab.solvers.reduced import interior_point as Hs


def held_apart(rec, h, h_ref):
    """The largest difference over the segments of the volume their window holds below ``h`` and below ``h_ref``
    (cell volumes): what the refill would make of the two answers (a full or an empty segment's height, or one in a
    gap of its cells, is not unique; what it holds is)."""
    v = np.empty(h.shape[0]); g = np.empty(h.shape[0]); c = np.empty(h.shape[0])
    zero = np.zeros_like(rec["fill"])
    Hs.excess(h, rec["ptr"], rec["lo"], rec["width"], rec["vol"], zero, v, g, c)
    g_ref = np.empty(h.shape[0])
    Hs.excess(h_ref, rec["ptr"], rec["lo"], rec["width"], rec["vol"], zero, v, g_ref, c)
    return float(np.abs(g - g_ref).max())


def held(h, ptr, lo, width, vol):
    """What each segment's window holds below ``h`` (cell volumes)."""
    v = np.empty(h.shape[0]); g = np.empty(h.shape[0]); c = np.empty(h.shape[0])
    Hs.excess(h, ptr, lo, width, vol, np.zeros_like(vol), v, g, c)
    return g


def shifted(rec, prev):
    """The final solve's warm heights moved, segment by segment, so that each keeps the balance ``V_s(h) - m_s`` it
    had in the loose solve's columns (``prev``): the re-placed cells then move no material between segments."""
    h = rec["h"].copy()
    if prev is None or prev["h_end"].shape != h.shape:
        return h
    old = held(prev["h_end"], prev["ptr"], prev["lo"], prev["width"], prev["vol"])
    m_old = np.add.reduceat(prev["fill"], prev["ptr"][:-1]) if prev["fill"].size else np.zeros_like(h)
    m_new = np.add.reduceat(rec["fill"], rec["ptr"][:-1]) if rec["fill"].size else np.zeros_like(h)
    for s in range(h.shape[0]):
        a, b = rec["ptr"][s], rec["ptr"][s + 1]
        pa, pb = prev["ptr"][s], prev["ptr"][s + 1]
        if a == b or pa == pb:
            continue
        target = old[s] - m_old[s] + m_new[s]
        total = rec["vol"][a:b].sum()
        if 0.0 < target < total and abs(target - held(h[s:s + 1], np.array([0, b - a]), rec["lo"][a:b],
                                                      rec["width"][a:b], rec["vol"][a:b])[0]) > 1e-12:
            h[s] = Hs.height_of(np.array([0, b - a]), rec["lo"][a:b], rec["width"][a:b], rec["vol"][a:b], 0, target)
    return h


def replay(rec, kn, trace_rows=600, h0=None):
    h, flux = (rec["h"] if h0 is None else h0).copy(), rec["flux"].copy()
    order = np.full(Hs.plan_size(rec["nbr"]), -1, np.int64)
    out = np.zeros(5)
    trace = np.zeros((trace_rows, 12))
    args = (rec["ptr"], rec["lo"], rec["width"], rec["vol"], rec["fill"], rec["nbr"], rec["gamma"], rec["tol_mass"],
            rec["tol_slope"])
    interior_point(h, flux, *args, rec["max_iterations"], out, rec["cones"], order, np.empty(0), kn, trace)
    its = int(out[0])
    restarted = False
    traces = [trace[:its + 1].copy()]
    if not out[3]:
        restarted = True
        if rec["cones"].shape[0]:
            h, flux = (rec["h"] if h0 is None else h0).copy(), rec["flux"].copy()
        out = np.zeros(5)
        trace = np.zeros((trace_rows, 12))
        interior_point(h, flux, *args, 4 * rec["max_iterations"], out, np.empty((0, 6)), order, np.empty(0), kn,
                       trace)
        its += int(out[0])
        traces.append(trace[:int(out[0]) + 1].copy())
    return its, restarted, bool(out[3]), h, traces


def main(argv):
    path = argv[0]
    kind = "final"
    kw = {}
    lo_rev, hi_rev, show, worst, shift = 0.0, 9.0, False, 5, False
    i = 1
    while i < len(argv):
        a = argv[i]
        if a in ("final", "loose"):
            kind = a
        elif a == "--from":
            lo_rev = float(argv[i + 1]); i += 1
        elif a == "--to":
            hi_rev = float(argv[i + 1]); i += 1
        elif a == "--shift":
            shift = True
        elif a == "--trace":
            show = True
        elif a == "--worst":
            worst = int(argv[i + 1]); i += 1
        else:
            k, v = a.split("=")
            kw[k] = float(v)
        i += 1
    kn = knobs(**kw)
    with open(path, "rb") as f:
        recs = pickle.load(f)
    loose = {}
    for r in recs:
        if r["loose"]:
            loose[r["k"]] = r  # the last loose solve of the step
    recs = [r for r in recs if r["loose"] == (kind == "loose") and lo_rev < r["k"] / 1200 <= hi_rev]
    rows = []
    for r in recs:
        its, restarted, ok, h, traces = replay(r, kn, h0=shifted(r, loose.get(r["k"])) if shift else None)
        dh = held_apart(r, h, r["h_end"])
        rows.append((r["k"], r["iterations"], its, restarted, ok, dh, traces))
    tried = sum(float(t[:, 11].sum()) for x in rows for t in x[6])
    new = np.array([x[2] for x in rows])
    print(f"  correctors tried: {tried / max(new.sum(), 1):.2f} an iteration; work in iterations if a corrector costs "
          f"0.15 of one: {(new.sum() + 0.15 * tried) / len(rows):.2f} a solve")
    old = np.array([x[1] for x in rows])
    print(f"{path} {kind} {kw}{' shifted' if shift else ''}: {len(rows)} solves; captured {old.mean():.2f} (max {old.max()}), "
          f"replayed {new.mean():.2f} (max {new.max()}, >= 40: {(new >= 40).sum()}, >= 20: {(new >= 20).sum()}), "
          f"restarts {sum(x[3] for x in rows)}, unconverged {sum(not x[4] for x in rows)}, "
          f"held below the heights, from the captured answer: largest {max(x[5] for x in rows):.2e} cell volumes")
    if show:
        for k, o, n, restarted, ok, dh, traces in sorted(rows, key=lambda x: -x[2])[:worst]:
            print(f"step {k} ({k / 1200:.4f} rev): captured {o}, replayed {n} {'restart' if restarted else ''}")
            for t in traces:
                for it, row in enumerate(t):
                    print(f"  {it:3d} aff {row[0]:.3f} step {row[1]:.3f} mu {row[2]:.2e} mass {row[3]:.2e} "
                          f"slope {row[4]:.1e} gap {row[5]:.1e} limit seg {int(row[6])} ({'s' if row[7] else 'z'}) "
                          f"worst seg {int(row[8])} sigma {row[9]:.2e}")


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    main(sys.argv[1:])
