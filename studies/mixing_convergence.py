"""Convergence of the intensity of segregation with the grid: the half-filled sphere (bi-axial) and the V-blender.

``--scene sphere``: the sphere (radius 0.5, fill 0.5, gamma 0.7) starts in octants and is
turned 90 degrees about x, then 90 about y, repeated.  ``--scene v_blender``: the
V-blender half full, bottom and top layers, turned about its horizontal axis (as in
``studies/mixing_blenders.toml``); ``v_blender_arms``: the same with one species in each
arm (halves across x = 0, a cell face at every even n, so the initial state is the same at
every grid, which the layers' is not); ``double_cone_halves``: a convex blender beside it.
``--steps`` steps a revolution of rotation angle (60), for ``--revolutions``; at each
``--n`` the table gives the intensity of segregation at chosen revolutions, the fitted tau
and bias, the largest difference of the curve from the next finer grid's and the order
that difference falls at (from three successive grids, whose refinement ratios differ:
:func:`difference_order`).  ``--scene`` also takes the other rotations of
``studies/mixing_sphere.toml`` (``sphere_fixed``, ``sphere_rock``, ``sphere_180_90``,
``sphere_45_45``), for their tau and bias at finer grids, and ``bin_blender``: the bin
blender of ``studies/mixing_blenders.toml`` (half full, bottom and top layers, about
``[1, 1, 0]``).  ``--lattice carried`` or ``flow`` sets the solver's ``lattice`` (the
default ``auto`` takes ``flow`` in these runs with species; ``docs/mixing.md``, "The
lattice along the flow").

Two scales.  The intensity of segregation of the run (``segregation_intensity``) is taken at
the cell scale, which shrinks with the grid: even an exact transport, which keeps every
point's species, gives a cell-scale intensity that rises with n wherever the flow has drawn
the species into striations thinner than a cell (without diffusion it tends to 1 as n grows,
whatever the flow; the table of the order towards 1 reads how fast).  So the table also
gives the intensity at one physical scale for every grid, over blocks of an eighth of the
grid's longest side, one partition at every n (:func:`fixed_blocks`), computed from the
concentration snapshots (4 a revolution): that one has a limit to converge to.  The order
is also estimated Richardson-style from the three finest grids, ``I(n) = I_inf + C n^-p``.
For runs of up to 5 revolutions a table gives the differences between successive grids at
every snapshot, at both scales, beside the material's own difference over the blocks (the
flow's convergence, the species aside).

``--save DIR`` writes each grid's result as it finishes (``DIR/SCENE_nN.npz``: the curves,
the block sums, the fit), so that a long series survives an interruption; ``--load DIR``
tabulates saved runs (cut to ``--revolutions`` where those are fewer, tau and bias refitted
to the prefix); ``--summary DIR`` gives the tau and bias of every saved rotation of the
sphere, both scales.

    NUMBA_NUM_THREADS=1 python studies/mixing_convergence.py --scene sphere --n 24 32 48 64 --revolutions 20 --save DIR
    python studies/mixing_convergence.py --load DIR --scene sphere --n 24 32 48 64 --revolutions 5
    python studies/mixing_convergence.py --summary DIR --n 32 48 64 --revolutions 20
    NUMBA_NUM_THREADS=1 python studies/mixing_convergence.py --scene v_blender_arms --n 24 32 48 64 --revolutions 3 --steps 120
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from granlab.mixing.measures import variance
from granlab.simulation import run_scene

AT = (0.5, 1, 2, 5, 10, 20)
#: the fixed scale: blocks of an eighth of the grid's longest side (n / BLOCKS cells)
BLOCKS = 8
#: snapshots a revolution (the fixed-scale intensity is computed from them)
FRAMES = 4


def fixed_scale_intensity(ds, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(revolutions, intensity) over blocks of an eighth of the grid's longest side, from the concentration snapshots."""
    return ds.frame_time.values / (2 * np.pi), block_intensity(*fixed_blocks(ds, n))


def block_intensity(volume: np.ndarray, fill: np.ndarray) -> np.ndarray:
    """The intensity of segregation over blocks (species volumes (frames, species, blocks), material (frames, blocks))."""
    out = np.array([variance(v, f) for v, f in zip(volume, fill)])
    return out / out[0]


def fixed_blocks(ds, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each snapshot's species volumes (frames, species, blocks) and material (frames, blocks) over fixed blocks.

    The blocks are cubes of side ``n h / BLOCKS`` (an eighth of the grid's longest side, the
    same length at every n) with faces at ``c + k n h / BLOCKS`` from the centre ``c`` of the
    grid's box along every axis: one physical partition at every grid, numbered
    ``(kz BLOCKS + ky) BLOCKS + kx``.  A cell that a block face cuts is shared between the
    blocks in proportion to its volume on either side (the field taken uniform over the
    cell), so the partition is exact at every n; where the grid's box is a cube of ``n``
    cells (the sphere) and ``BLOCKS`` divides ``n``, every face is a cell face and the blocks
    are the ``n / BLOCKS``-cell blocks of the grid.  Assigning a cut cell wholly to the block
    of its centre would move the faces of the V-blender's blocks (its box is ``n`` cells
    long but not ``n`` cells wide or high, so its sides' cell counts are not multiples of
    ``n / BLOCKS``) by up to ``h / 2``, differently at every n.
    """
    h = float(ds.attrs["grid_h"])
    side = n * h / BLOCKS
    weights = [overlap_weights(ds[name].values, h, side) for name in ("z", "y", "x")]
    conc = ds.concentration.values
    fills = ds.fill.values
    frames, count = conc.shape[:2]
    volume = np.zeros((frames, count, BLOCKS**3))
    fill = np.zeros((frames, BLOCKS**3))
    for k in range(frames):
        f = fills[k].astype(float)
        fill[k] = to_blocks(f, weights)
        for i in range(count):
            volume[k, i] = to_blocks(conc[k, i].astype(float) * f, weights)
    return volume, fill


def overlap_weights(centres: np.ndarray, h: float, side: float) -> np.ndarray:
    """(cells, BLOCKS): the share of each cell ``[c - h/2, c + h/2]`` in each block of ``side``, faces from the middle."""
    middle = 0.5 * (centres[0] + centres[-1])
    faces = middle + (np.arange(BLOCKS + 1) - BLOCKS / 2) * side
    lo = np.maximum((centres - h / 2)[:, None], faces[None, :-1])
    hi = np.minimum((centres + h / 2)[:, None], faces[None, 1:])
    return np.clip(hi - lo, 0.0, None) / h


def to_blocks(a: np.ndarray, weights) -> np.ndarray:
    """The sums of a cell field ``a`` (nz, ny, nx) over the blocks, each cell shared by ``weights`` (z, y, x)."""
    wz, wy, wx = weights
    return np.einsum("zyx,za,yb,xc->abc", a, wz, wy, wx, optimize=True).ravel()


def difference_order(ns, d1: float, d2: float) -> float:
    """The order p at which ``d1 = |I(n1) - I(n2)|`` and ``d2 = |I(n2) - I(n3)|`` fall: ``I = I_inf + C n^-p``.

    Successive grids refine by different ratios (24, 32, 48, 64), so the ratio ``d1 / d2`` is
    compared with ``(n1^-p - n2^-p) / (n2^-p - n3^-p)``; NaN where no p > 0 gives it.
    """
    return richardson(ns, [0.0, d1, d1 + d2])[0]


def richardson(ns, values) -> tuple[float, float]:
    """(p, I_inf) of ``I(n) = I_inf + C n^-p`` through three grids ``ns`` (ascending); NaN where it has none."""
    (n1, n2, n3), (a, b, c) = ns, values
    if (b - a) * (c - b) <= 0 or c == b:
        return float("nan"), float("nan")
    target = (b - a) / (c - b)

    def ratio(p):
        return (n1**-p - n2**-p) / (n2**-p - n3**-p)

    lo, hi = 1e-3, 8.0
    if not (ratio(lo) - target) * (ratio(hi) - target) < 0:
        return float("nan"), float("nan")
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if (ratio(lo) - target) * (ratio(mid) - target) <= 0:
            hi = mid
        else:
            lo = mid
    p = 0.5 * (lo + hi)
    C = (c - b) / (n2**-p - n3**-p)
    return p, c + C * n3**-p


#: the rotations of studies/mixing_sphere.toml, by name (``sphere`` is the bi-axial 90/90)
SPHERE_ROTATIONS = {
    "sphere": {"kind": "sequence", "segments": [{"axis": [1, 0, 0], "angle": 90.0},
                                                {"axis": [0, 1, 0], "angle": 90.0}]},
    "sphere_fixed": {"kind": "fixed_axis", "axis": [0, 1, 0]},
    "sphere_rock": {"kind": "wobbled_axis", "axis": [0, 1, 0], "beta": 20.0, "ratio": 0.25, "mode": "rock"},
    "sphere_180_90": {"kind": "sequence", "segments": [{"axis": [1, 0, 0], "angle": 180.0},
                                                       {"axis": [0, 1, 0], "angle": 90.0}]},
    "sphere_45_45": {"kind": "sequence", "segments": [{"axis": [1, 0, 0], "angle": 45.0},
                                                      {"axis": [0, 1, 0], "angle": 45.0}]},
}


#: the rotations' names in the tables
ROTATION_NAMES = {"sphere": "bi-axial 90/90", "sphere_fixed": "fixed axis", "sphere_rock": "rocking axis",
                  "sphere_180_90": "bi-axial 180/90", "sphere_45_45": "bi-axial 45/45"}


def scene(n: int, revolutions: float, kind: str = "sphere", steps: int = 60, lattice: str | None = None) -> dict:
    d = _scene(n, revolutions, kind, steps)
    if lattice is not None:
        d["solver"] = {"kind": "newton", "lattice": lattice}
    return d


#: the blenders' scenes: container, rotation axis and origin, species
BLENDERS = {
    "v_blender": ("v_blender", [0, 1, 0], [0, 0, 0], {"kind": "layers", "axis": [0, 0, 1], "layers": 2}),
    "v_blender_arms": ("v_blender", [0, 1, 0], [0, 0, 0], {"kind": "halves", "normal": [1, 0, 0], "offset": 0.0}),
    "double_cone_halves": ("double_cone", [0, 1, 0], [0, 0, 0], {"kind": "halves", "normal": [1, 0, 0], "offset": 0.0}),
    "bin_blender": ("bin_blender", [1, 1, 0], [0, 0, 0.8], {"kind": "layers", "axis": [0, 0, 1], "layers": 2}),
}


def _scene(n: int, revolutions: float, kind: str, steps: int) -> dict:
    common = {"material": {"fill": 0.5, "gamma": 0.7}, "grid": {"n": n}, "output": {"every": steps // FRAMES}}
    if kind in BLENDERS:
        container, axis, origin, species = BLENDERS[kind]
        return {"container": {"kind": container}, **common,
                "rotation": {"axis": axis, "origin": origin, "steps_per_revolution": steps, "revolutions": revolutions},
                "species": species}
    return {"container": {"kind": "sphere", "radius": 0.5}, **common,
            "rotation": dict(SPHERE_ROTATIONS[kind], steps_per_revolution=steps, revolutions=revolutions),
            "species": {"kind": "octants"}}


def run_one(n: int, revolutions: float, kind: str, steps: int = 60, lattice: str | None = None) -> dict:
    """One grid's curves: the cell-scale series, the block-scale series, the fitted tau / bias, drift, wall seconds."""
    start = time.perf_counter()
    ds = run_scene(scene(n, revolutions, kind, steps, lattice))
    rev = ds.time.values / (2 * np.pi)
    block_volume, block_fill = fixed_blocks(ds, n)
    block_rev, block_i = ds.frame_time.values / (2 * np.pi), block_intensity(block_volume, block_fill)
    drift = float(np.abs(ds.species_volume.values - ds.species_volume.values[0]).max()
                  / ds.material_volume.values[0])
    moved = ds.moved_volume.values if "moved_volume" in ds else np.ones_like(rev)
    return {"n": n, "rev": rev, "intensity": ds.segregation_intensity.values, "moved": moved,
            "block_rev": block_rev, "block_intensity": block_i, "block_volume": block_volume,
            "block_fill": block_fill, "potential_energy": ds.potential_energy.values,
            "tau": float(ds.attrs["mixing_tau"]), "bias": float(ds.attrs["mixing_bias"]),
            "drift": drift, "seconds": time.perf_counter() - start, "revolutions": revolutions, "steps": steps}


def save(result: dict, directory: str, kind: str) -> str:
    """Write one grid's result to ``directory/KIND_nN.npz`` (so that a long series survives an interrupted study)."""
    import os

    os.makedirs(directory, exist_ok=True)
    path = os.path.join(directory, f"{kind}_n{result['n']}.npz")
    np.savez(path, **{k: np.asarray(v) for k, v in result.items()})
    return path


def load(directory: str, kind: str, ns) -> list[dict]:
    """The saved results of ``kind`` at the grids ``ns`` (those present)."""
    import os

    out = []
    for n in ns:
        path = os.path.join(directory, f"{kind}_n{n}.npz")
        if os.path.exists(path):
            with np.load(path) as f:
                r = {k: f[k] for k in f.files}
            out.append({k: (v.item() if v.ndim == 0 else v) for k, v in r.items()})
    return out


def truncated(result: dict, revolutions: float) -> dict:
    """A saved result cut to its first ``revolutions`` (a prefix of a longer run), tau and bias refitted to the prefix."""
    from granlab.mixing.measures import fit_tau_bias

    if revolutions >= float(result["revolutions"]):
        return result
    r = dict(result)
    keep = r["rev"] <= revolutions + 1e-9
    frames = r["block_rev"] <= revolutions + 1e-9
    for key in ("rev", "intensity", "moved", "potential_energy"):
        if key in r:
            r[key] = r[key][keep]
    for key in ("block_rev", "block_intensity", "block_volume", "block_fill"):
        if key in r:
            r[key] = r[key][frames]
    r["tau"], r["bias"] = fit_tau_bias(r["rev"], r["intensity"], r["moved"])
    r["revolutions"] = revolutions
    r["seconds"] = float("nan")
    return r


TITLES = {"sphere": "half-filled sphere, bi-axial 90/90, octants", "v_blender": "V-blender, half full, two layers",
          "v_blender_arms": "V-blender, half full, one species in each arm (halves across x = 0)",
          "double_cone_halves": "double cone (convex), half full, halves across x = 0",
          "sphere_fixed": "half-filled sphere, fixed axis, octants",
          "sphere_rock": "half-filled sphere, rocking axis, octants",
          "sphere_180_90": "half-filled sphere, bi-axial 180/90, octants",
          "sphere_45_45": "half-filled sphere, bi-axial 45/45, octants",
          "bin_blender": "bin blender about [1, 1, 0], half full, two layers"}


def table(results: list[dict], kind: str, command: str) -> None:
    """Print the convergence tables (cell scale, blocks of n / BLOCKS, Richardson, the change between the last two)."""
    from granlab.mixing.measures import fit_tau_bias

    results = sorted(results, key=lambda r: r["n"])
    ns = [int(r["n"]) for r in results]
    revolutions = float(results[0]["revolutions"])
    steps = int(results[0]["steps"])
    curves = {int(r["n"]): (r["rev"], r["intensity"]) for r in results}
    fixed = {int(r["n"]): (r["block_rev"], r["block_intensity"]) for r in results}
    at = [a for a in AT if a <= revolutions]
    print(f"# Convergence of the intensity of segregation: {TITLES[kind]}\n")
    print(f"`{command}`: gamma 0.7, {steps} steps a revolution, the stratified layer.\n")
    print("| n | " + " | ".join(f"I at {a:g} rev" for a in at) + " | tau (rev) | bias | max abs(I - I_next finer) | "
          "order | species drift | wall s |")
    print("|---|" + "---|" * (len(at) + 6))
    diffs = {a: curve_difference(curves[a], curves[b]) for a, b in zip(ns, ns[1:])}
    for i, r in enumerate(results):
        n = ns[i]
        rev, intensity = curves[n]
        values = [float(np.interp(a, rev, intensity)) for a in at]
        diff = diffs.get(n)
        order = ""
        if diff is not None and i + 2 < len(ns) and diffs[ns[i + 1]] > 0:
            order = f"{difference_order(ns[i:i + 3], diff, diffs[ns[i + 1]]):.2f}"
        print(f"| {n} | " + " | ".join(f"{v:.4f}" for v in values)
              + f" | {r['tau']:.3f} | {r['bias']:.4f} | "
              f"{'' if diff is None else f'{diff:.4f}'} | {order} | {r['drift']:.1e} | {r['seconds']:.0f} |")
    print(f"\nAt one scale for every grid, blocks of n / {BLOCKS} cells (from {FRAMES} snapshots a revolution; tau and "
          "bias fitted to these points):\n")
    print("| n | " + " | ".join(f"I at {a:g} rev" for a in at) + " | tau (rev) | bias | max abs(I - I_next finer) | "
          "order |")
    print("|---|" + "---|" * (len(at) + 4))
    fits = {n: fit_tau_bias(*fixed[n]) for n in ns}
    bdiffs = {a: curve_difference(fixed[a], fixed[b]) for a, b in zip(ns, ns[1:])}
    for i, n in enumerate(ns):
        rev, intensity = fixed[n]
        diff = bdiffs.get(n)
        order = ""
        if diff is not None and i + 2 < len(ns) and bdiffs[ns[i + 1]] > 0:
            order = f"{difference_order(ns[i:i + 3], diff, bdiffs[ns[i + 1]]):.2f}"
        print(f"| {n} | " + " | ".join(f"{np.interp(a, rev, intensity):.4f}" for a in at)
              + f" | {fits[n][0]:.3f} | {fits[n][1]:.4f} | {'' if diff is None else f'{diff:.4f}'} | {order} |")
    if len(ns) >= 2 and revolutions <= 5:
        by_time(results, ns)
    if len(ns) >= 3:
        three = ns[-3:]
        print(f"\nRichardson from n = {', '.join(map(str, three))} (I = I_inf + C n^-p):\n")
        print("| measure | " + " | ".join(f"p at {a:g} rev" for a in at) + " | I_inf at the last |")
        print("|---|" + "---|" * (len(at) + 1))
        for label, series in (("cell scale", curves), (f"blocks of n/{BLOCKS}", fixed)):
            ps = [richardson(three, [float(np.interp(a, *series[n])) for n in three]) for a in at]
            print(f"| {label} | " + " | ".join(f"{p:.2f}" for p, _ in ps) + f" | {ps[-1][1]:.4f} |")
    if len(ns) >= 2:
        print("\nOrder towards the cell scale's limit, I_inf = 1 (no diffusion: every point keeps its species), "
              "p = log((1 - I_coarse) / (1 - I_fine)) / log(n_fine / n_coarse):\n")
        print("| grids | " + " | ".join(f"p at {a:g} rev" for a in at) + " |")
        print("|---|" + "---|" * len(at))
        for a, b in zip(ns, ns[1:]):
            ps = [order_to_one(a, b, float(np.interp(t, *curves[a])), float(np.interp(t, *curves[b]))) for t in at]
            print(f"| {a} -> {b} | " + " | ".join(f"{p:.2f}" for p in ps) + " |")
        a, b = results[-2], results[-1]
        tau_c = b["tau"] / a["tau"] - 1
        bias_c = b["bias"] / a["bias"] - 1 if a["bias"] > 0 else float("nan")
        tau_f = fits[ns[-1]][0] / fits[ns[-2]][0] - 1
        bias_f = fits[ns[-1]][1] / fits[ns[-2]][1] - 1 if fits[ns[-2]][1] > 0 else float("nan")
        print(f"\nFrom n = {ns[-2]} to {ns[-1]}: cell scale tau {100 * tau_c:+.1f} %, bias {100 * bias_c:+.1f} %; "
              f"blocks of n/{BLOCKS} tau {100 * tau_f:+.1f} %, bias {100 * bias_f:+.1f} %.")


def by_time(results: list[dict], ns) -> None:
    """At every snapshot: I - I_next finer at both scales, and how far apart the grids' material lies over the blocks.

    The last is ``sum_b abs(m_b - m'_b)``, ``m_b`` a block's share of the material: the
    flow's own difference between the grids at the blocks' scale, the species aside.
    """
    pairs = list(zip(ns, ns[1:]))
    by_n = {int(r["n"]): r for r in results}
    print(f"\nAt each snapshot, I(n) - I(next finer n) at the cell scale | over blocks of n/{BLOCKS} | the material's "
          "difference over the blocks, sum abs(share - share'):\n")
    print("| rev | " + " | ".join(f"cell {a}-{b}" for a, b in pairs) + " | "
          + " | ".join(f"blocks {a}-{b}" for a, b in pairs) + " | " + " | ".join(f"material {a}-{b}" for a, b in pairs)
          + " |")
    print("|---|" + "---|" * (3 * len(pairs)))
    for k, t in enumerate(by_n[ns[0]]["block_rev"]):
        cell, block, material = [], [], []
        for a, b in pairs:
            ra, rb = by_n[a], by_n[b]
            cell.append(np.interp(t, ra["rev"], ra["intensity"]) - np.interp(t, rb["rev"], rb["intensity"]))
            block.append(ra["block_intensity"][k] - rb["block_intensity"][k])
            fa, fb = ra["block_fill"][k], rb["block_fill"][k]
            material.append(np.abs(fa / fa.sum() - fb / fb.sum()).sum())
        print(f"| {t:.2f} | " + " | ".join(f"{v:+.4f}" for v in cell) + " | " + " | ".join(f"{v:+.4f}" for v in block)
              + " | " + " | ".join(f"{v:.4f}" for v in material) + " |")


def summary(directory: str, ns, revolutions: float) -> None:
    """tau and bias of every rotation of ``SPHERE_ROTATIONS`` saved in ``directory``: one row a rotation, both scales."""
    from granlab.mixing.measures import fit_tau_bias

    rows = []
    for kind in SPHERE_ROTATIONS:
        results = {int(r["n"]): truncated(r, revolutions) for r in load(directory, kind, ns)}
        if results:
            rows.append((kind, results))
    grids = sorted({n for _, results in rows for n in results})
    for label in ("cell scale", f"blocks of n/{BLOCKS}"):
        print(f"\n{label}, {revolutions:g} revolutions:\n")
        print("| rotation | " + " | ".join(f"tau n={n}" for n in grids) + " | tau change | "
              + " | ".join(f"bias n={n}" for n in grids) + " | bias change |")
        print("|---|" + "---|" * (2 * len(grids) + 2))
        for kind, results in rows:
            if label == "cell scale":
                fits = {n: (r["tau"], r["bias"]) for n, r in results.items()}
            else:
                fits = {n: fit_tau_bias(r["block_rev"], r["block_intensity"]) for n, r in results.items()}
            cells = []
            for k in (0, 1):
                values = [f"{fits[n][k]:.3f}" if n in fits else "" for n in grids]
                a, b = grids[-2], grids[-1]
                change = (f"{100 * (fits[b][k] / fits[a][k] - 1):+.1f} %"
                          if a in fits and b in fits and fits[a][k] > 1e-6 else "")
                cells.append(" | ".join(values) + f" | {change}")
            print(f"| {ROTATION_NAMES[kind]} | " + " | ".join(cells) + " |")


def order_to_one(n1: int, n2: int, i1: float, i2: float) -> float:
    """The order p of ``1 - I = C n^-p`` through two grids; NaN where the finer is not nearer 1."""
    if not (0 < 1 - i2 < 1 - i1):
        return float("nan")
    return float(np.log((1 - i1) / (1 - i2)) / np.log(n2 / n1))


def curve_difference(coarse, fine) -> float:
    """The largest ``abs(I_coarse - I_fine)`` over the coarse curve's times (the fine one interpolated to them)."""
    rev, intensity = coarse
    return float(np.abs(intensity - np.interp(rev, *fine)).max())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[24, 32, 48])
    ap.add_argument("--revolutions", type=float, default=10.0)
    ap.add_argument("--steps", type=int, default=60, help="steps a revolution (of rotation angle)")
    ap.add_argument("--scene", choices=("v_blender", "v_blender_arms", "double_cone_halves", "bin_blender",
                                        *SPHERE_ROTATIONS), default="sphere")
    ap.add_argument("--lattice", choices=("carried", "flow"), help="the solver's lattice (default: auto)")
    ap.add_argument("--save", metavar="DIR", help="write each grid's curves to DIR/SCENE_nN.npz as it finishes")
    ap.add_argument("--load", metavar="DIR", help="tabulate the curves saved in DIR (runs nothing; cut to "
                    "--revolutions where those are fewer than were run, tau and bias refitted)")
    ap.add_argument("--summary", metavar="DIR", help="tau and bias of the sphere's rotations saved in DIR")
    args = ap.parse_args()
    if args.summary:
        summary(args.summary, args.n, args.revolutions)
        return
    if args.load:
        results = [truncated(r, args.revolutions) for r in load(args.load, args.scene, args.n)]
    else:
        results = []
        for n in args.n:
            results.append(run_one(n, args.revolutions, args.scene, args.steps, args.lattice))
            if args.save:
                save(results[-1], args.save, args.scene)
    revolutions = float(results[0]["revolutions"])
    steps = int(results[0]["steps"])
    grids = " ".join(str(int(r["n"])) for r in results)
    lattice = f" --lattice {args.lattice}" if args.lattice else ""
    command = (f"NUMBA_NUM_THREADS=1 python studies/mixing_convergence.py --scene {args.scene} --n {grids} "
               f"--revolutions {revolutions:g}" + ("" if steps == 60 else f" --steps {steps}") + lattice)
    if args.load:
        run = max(float(r["revolutions"]) for r in load(args.load, args.scene, args.n))
        command = (f"NUMBA_NUM_THREADS=1 python studies/mixing_convergence.py --scene {args.scene} --n N "
                   f"--revolutions {run:g}" + ("" if steps == 60 else f" --steps {steps}") + lattice
                   + f" --save DIR` for each N, then `python studies/mixing_convergence.py --load DIR --scene "
                   f"{args.scene} --n {grids} --revolutions {revolutions:g}")
    table(results, args.scene, command)


if __name__ == "__main__":
    main()
