"""Convergence of the intensity of segregation with the grid: the half-filled sphere (bi-axial) and the V-blender.

``--scene sphere``: the sphere (radius 0.5, fill 0.5, gamma 0.7) starts in octants and is
turned 90 degrees about x, then 90 about y, repeated.  ``--scene v_blender``: the
V-blender half full, bottom and top layers, turned about its horizontal axis (as in
``studies/mixing_blenders.toml``).  60 steps a revolution of rotation angle, for
``--revolutions``; at each ``--n`` the table gives the intensity of segregation at chosen
revolutions, the fitted tau and bias, the largest difference of the curve from the next
finer grid's and the order that difference falls at (``log(d_coarse / d_fine) /
log(n_fine / n_coarse)`` over successive pairs).

    NUMBA_NUM_THREADS=1 python studies/mixing_convergence.py --n 24 32 48 64 > reports/mixing_convergence/README.md
    NUMBA_NUM_THREADS=1 python studies/mixing_convergence.py --scene v_blender --n 24 32 48 64 --revolutions 3
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from granlab.simulation import run_scene

AT = (0.5, 1, 2, 5, 10, 20)


def scene(n: int, revolutions: float, kind: str = "sphere") -> dict:
    if kind == "v_blender":
        return {"container": {"kind": "v_blender"}, "material": {"fill": 0.5, "gamma": 0.7}, "grid": {"n": n},
                "output": {"every": 600},
                "rotation": {"axis": [0, 1, 0], "origin": [0, 0, 0], "steps_per_revolution": 60,
                             "revolutions": revolutions},
                "species": {"kind": "layers", "axis": [0, 0, 1], "layers": 2}}
    return {"container": {"kind": "sphere", "radius": 0.5}, "material": {"fill": 0.5, "gamma": 0.7},
            "grid": {"n": n}, "output": {"every": 600},
            "rotation": {"kind": "sequence", "segments": [{"axis": [1, 0, 0], "angle": 90.0},
                                                           {"axis": [0, 1, 0], "angle": 90.0}],
                         "steps_per_revolution": 60, "revolutions": revolutions},
            "species": {"kind": "octants"}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[24, 32, 48])
    ap.add_argument("--revolutions", type=float, default=10.0)
    ap.add_argument("--scene", choices=("sphere", "v_blender"), default="sphere")
    args = ap.parse_args()
    curves, rows = {}, []
    for n in args.n:
        start = time.perf_counter()
        ds = run_scene(scene(n, args.revolutions, args.scene))
        rev = ds.time.values / (2 * np.pi)
        curves[n] = (rev, ds.segregation_intensity.values)
        drift = float(np.abs(ds.species_volume.values - ds.species_volume.values[0]).max()
                      / ds.material_volume.values[0])
        rows.append((n, ds, time.perf_counter() - start, drift))
    at = [a for a in AT if a <= args.revolutions]
    title = {"sphere": "half-filled sphere, bi-axial 90/90, octants", "v_blender": "V-blender, half full, two layers"}
    print(f"# Convergence of the intensity of segregation: {title[args.scene]}\n")
    print(f"`NUMBA_NUM_THREADS=1 python studies/mixing_convergence.py --scene {args.scene} --n "
          f"{' '.join(map(str, args.n))} --revolutions {args.revolutions:g}`: gamma 0.7, 60 steps a revolution, the "
          "stratified layer.\n")
    print("| n | " + " | ".join(f"I at {a:g} rev" for a in at) + " | tau (rev) | bias | max abs(I - I_next finer) | "
          "order | species drift | wall s |")
    print("|---|" + "---|" * (len(at) + 6))
    ns = sorted(args.n)
    diffs = {}
    for a, b in zip(ns, ns[1:]):
        diffs[a] = float(np.abs(curves[a][1] - curves[b][1]).max())
    for n, ds, seconds, drift in sorted(rows, key=lambda r: r[0]):
        rev, intensity = curves[n]
        values = [float(np.interp(a, rev, intensity)) for a in at]
        diff = diffs.get(n)
        i = ns.index(n)
        order = ""
        if diff is not None and i + 1 < len(ns) and ns[i + 1] in diffs and diffs[ns[i + 1]] > 0:
            order = f"{np.log(diff / diffs[ns[i + 1]]) / np.log(ns[i + 1] / n):.2f}"
        print(f"| {n} | " + " | ".join(f"{v:.4f}" for v in values)
              + f" | {ds.attrs['mixing_tau']:.3f} | {ds.attrs['mixing_bias']:.4f} | "
              f"{'' if diff is None else f'{diff:.4f}'} | {order} | {drift:.1e} | {seconds:.0f} |")


if __name__ == "__main__":
    main()
