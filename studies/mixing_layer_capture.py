"""Capture the layer kernel's inputs on chosen steps of a run, for profiling it and comparing versions.

Runs the cost study's sphere (n = 48, bi-axial 90/90, 60 steps a revolution) for three
revolutions and saves every argument of ``stratified_carry`` (before the call) on the
flowing steps in ``[first, last)`` of the calls, one ``.npz`` a step:

    NUMBA_NUM_THREADS=1 python studies/mixing_layer_capture.py OUTDIR [first last]

Replaying them (``np.load`` each file, the kernel called on copies of its mutable
arguments) times the kernel alone and checks a change of it bit for bit
(``reports/mixing_cost/README.md``).
"""

from __future__ import annotations

import copy
import os
import sys

import numpy as np

import granlab.mixing.column_transport as ct
from granlab.simulation import run_scene

sys.path.insert(0, os.path.dirname(__file__))
from mixing_cost import SCENES  # noqa: E402

NAMES = ("ptr", "cell", "width", "vol", "old", "new", "ea", "eb", "ef", "order", "label", "npockets", "slope", "up",
         "parcel", "offset", "used", "stratum", "spread", "volume", "unreached", "tr_cell", "tr_off", "tr_u",
         "tr_moved", "position", "lateral_on")


def main():
    out = sys.argv[1]
    first, last = (int(sys.argv[2]), int(sys.argv[3])) if len(sys.argv) > 3 else (125, 145)
    os.makedirs(out, exist_ok=True)
    kernel = ct.stratified_carry
    calls = [0]

    def capture(*args):
        k = calls[0]
        calls[0] += 1
        if first <= k < last:
            np.savez(os.path.join(out, f"step{k:04d}.npz"), **{n: np.asarray(a) for n, a in zip(NAMES, args)})
        return kernel(*args)

    ct.stratified_carry = capture
    scene = copy.deepcopy(SCENES["sphere n=48 fill 0.5, bi-axial 90/90, 60 steps/rev, 3 rev"])
    run_scene(scene)
    print("calls", calls[0])


if __name__ == "__main__":
    main()
