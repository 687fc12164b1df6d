"""The exact checks of the species transport, with their numbers (the slow tests assert the same).

    NUMBA_NUM_THREADS=1 python studies/mixing_exact.py > reports/mixing_exact/README.md

1. No axial transport: halves split by the plane through the centre across a fixed
   horizontal axis, 20 revolutions (drum and sphere, n = 24, 60 steps a revolution): the
   fraction of each half that crossed; with the rocking axis and the bi-axial sequence.
2. Unmixed core: a drum about its own axis filled more than half; the cells more than two
   cells inside the core radius d keep their species, and the unreached volume against
   pi d^2 L, in units of one cell layer around the core (2 pi d h L).
3. The stress smoke scenes with octants (solver newton): the largest species drift (of
   the material), the largest |sum of species - fill| of a cell (cell volumes), the most a
   step put through the pools (of the material), the flowing steps.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from test_mixing_transport import drum, steps, unmixed_core  # noqa: E402

from granlab.scene import SceneError, scene_from_dict  # noqa: E402
from granlab.simulation import build_run  # noqa: E402
from granlab.study import load_study  # noqa: E402

SPHERE = {"kind": "sphere", "radius": 0.5}
BIAXIAL = {"kind": "sequence", "segments": [{"axis": [1, 0, 0], "angle": 90.0}, {"axis": [0, 1, 0], "angle": 90.0}]}
ROCK = {"kind": "wobbled_axis", "axis": [0, 1, 0], "beta": 20.0, "ratio": 0.25, "mode": "rock"}


def crossed(container, rotation, revolutions, n=24, spr=60):
    d = drum(fill=0.5, n=n, spr=spr, revolutions=revolutions, species={"kind": "halves", "normal": [0, 1, 0]},
             rotation={**rotation, "steps_per_revolution": spr, "revolutions": revolutions})
    d["container"] = container
    for run, field, k, old, new, before, changed in steps(d):
        pass
    x, y, z = run.grid.centres()
    Y = np.broadcast_to(y, run.initial_fill.shape).ravel()[field.index]
    half = field.volume.sum() / 2
    return (field.volume[0][Y > 0].sum() + field.volume[1][Y < 0].sum()) / half


def stress_rows():
    study = load_study(ROOT / "studies" / "stress_smoke.toml")
    for scene in study.runs:
        d = copy.deepcopy(scene.config)
        d["species"] = {"kind": "octants"}
        d["solver"] = {"kind": "newton"}
        try:
            build_run(scene_from_dict(d))
        except SceneError as e:
            yield scene.name, None, str(e)
            continue
        drift = sums = pooled = 0.0
        flowing = 0
        start = material = None
        for run, field, k, old, new, before, changed in steps(d):
            if start is None:
                start = before.sum(axis=1)
                material = float(start.sum())
            v = field.volume
            drift = max(drift, float(np.abs(v.sum(axis=1) - start).max()) / material)
            sums = max(sums, float(np.abs(v.sum(axis=0) - new.ravel()[field.index]).max()))
            if changed:
                flowing += 1
                pooled = max(pooled, field.pooled / material)
        yield scene.name, (drift, sums, pooled, flowing), ""


def main():
    print("# Exact checks of the species transport\n")
    print("`NUMBA_NUM_THREADS=1 python studies/mixing_exact.py` (its docstring says what each number is).\n")
    print("## No axial transport (fraction of each half across the plane, n = 24, 60 steps a revolution)\n")
    print("| container | rotation | revolutions | crossed | wall s |")
    print("|---|---|---|---|---|")
    for cname, container in (("drum", {"kind": "cylinder", "radius": 0.5, "length": 1.0}), ("sphere", SPHERE)):
        for rname, rotation, revs in (("fixed axis y", {"kind": "fixed_axis", "axis": [0, 1, 0]}, 20),
                                      ("rocking axis (20 deg, ratio 0.25)", ROCK, 5),
                                      ("bi-axial 90/90", BIAXIAL, 5)):
            if cname == "drum" and rotation is BIAXIAL:
                continue
            t = time.perf_counter()
            c = crossed(container, rotation, revs)
            print(f"| {cname} | {rname} | {revs} | {c:.2e} | {time.perf_counter() - t:.0f} |", flush=True)
    print("\n## Unmixed core (drum about its own axis)\n")
    print("| fill | n | steps/rev | revolutions | core cells (> 2 cells inside) | their species kept | "
          "unreached (m3) | pi d^2 L (m3) | difference / one cell layer |")
    print("|---|---|---|---|---|---|---|---|---|")
    for fill, n, spr, revs in ((0.7, 32, 60, 20), (0.8, 24, 60, 20), (0.6, 24, 60, 20)):
        c = unmixed_core(fill, n, spr, revs)
        print(f"| {fill} | {n} | {spr} | {revs} | {c['cells']} | {'yes' if c['kept'] else 'NO'} | "
              f"{c['unreached']:.5f} | {c['core']:.5f} | {(c['unreached'] - c['core']) / c['layer']:+.3f} |",
              flush=True)
    print("\n## Stress smoke scenes with octants (solver newton)\n")
    print("| scene | species drift | max abs(sum - fill) | most pooled in a step | flowing steps |")
    print("|---|---|---|---|---|")
    for name, row, why in stress_rows():
        if row is None:
            print(f"| {name} | refused: {why} | | | |")
        else:
            print(f"| {name} | {row[0]:.1e} | {row[1]:.1e} | {row[2]:.1e} | {row[3]} |", flush=True)


if __name__ == "__main__":
    main()
