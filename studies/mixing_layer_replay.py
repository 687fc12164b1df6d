"""Replay captured steps of the layer's kernel through two versions of it, alternating in one process.

``studies/mixing_layer_capture.py`` saves the kernel's arguments on chosen steps; this
loads them and calls two copies of the kernel on copies of its mutable arguments, round
after round, A then B: processor ms a step of each (the smallest and the median over the
rounds, the first round left out: it compiles) and whether B's markers, species volumes,
unreached volumes, tracers and pooled volumes are A's bit for bit.  A version is a folder
holding its ``layer.py`` and ``markers.py`` (e.g. ``git show REV:granlab/mixing/layer.py``);
both are imported as packages of their own from a scratch folder.

    NUMBA_NUM_THREADS=1 python studies/mixing_layer_replay.py CAPDIR DIR_A DIR_B [rounds] [scratch]

Both versions share the process, the machine's load and its caches' state, so their
ratio is steadier than two processes' timings (``reports/mixing_cost/README.md``).
"""

from __future__ import annotations

import glob
import importlib
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mixing_layer_capture import NAMES  # noqa: E402

MUTABLE = ("parcel", "offset", "used", "volume", "unreached", "tr_cell", "tr_off", "tr_u", "tr_moved")


def _load_version(folder, name, scratch):
    """Import ``folder``'s layer.py and markers.py as the package ``name`` under ``scratch``."""
    pkg = os.path.join(scratch, name)
    os.makedirs(pkg, exist_ok=True)
    for f in ("layer.py", "markers.py"):
        with open(os.path.join(folder, f)) as src, open(os.path.join(pkg, f), "w") as dst:
            dst.write(src.read())
    open(os.path.join(pkg, "__init__.py"), "w").close()
    return importlib.import_module(f"{name}.layer")


def main():
    capdir, dir_a, dir_b = sys.argv[1:4]
    rounds = int(sys.argv[4]) if len(sys.argv) > 4 else 10
    scratch = sys.argv[5] if len(sys.argv) > 5 else tempfile.mkdtemp(prefix="layer_replay_")
    sys.path.insert(0, scratch)
    kernels = [_load_version(dir_a, "layer_a", scratch), _load_version(dir_b, "layer_b", scratch)]
    steps = []
    for f in sorted(glob.glob(os.path.join(capdir, "step*.npz"))):
        z = np.load(f)
        steps.append([z[n].item() if z[n].ndim == 0 else z[n] for n in NAMES])
    works = [k.LayerWork() for k in kernels]
    times = [[], []]
    same = True
    for _ in range(rounds):
        outs = []
        for w, kernel in enumerate(kernels):
            copies = [[x.copy() if n in MUTABLE else x for n, x in zip(NAMES, a)] for a in steps]
            start = time.process_time()
            pooled = [kernel.stratified_carry(*c, work=works[w]) for c in copies]
            times[w].append((time.process_time() - start) * 1e3 / len(steps))
            outs.append((pooled, copies))
        for s in range(len(steps)):
            same &= outs[0][0][s] == outs[1][0][s]
            for n, a, b in zip(NAMES, outs[0][1][s], outs[1][1][s]):
                if n in MUTABLE:
                    same &= bool(np.array_equal(a, b))
    t = np.array(times)[:, 1:]
    print(f"{len(steps)} steps, {rounds} rounds: A {t[0].min():.2f} ms a step (median {np.median(t[0]):.2f}), "
          f"B {t[1].min():.2f} (median {np.median(t[1]):.2f}); B/A {t[1].min() / t[0].min():.3f}, "
          f"median of the rounds' ratios {np.median(t[1] / t[0]):.3f}; B bit for bit A's: {same}")


if __name__ == "__main__":
    main()
