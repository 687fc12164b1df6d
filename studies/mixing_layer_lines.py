"""The layer kernel's time by function and source line: captured steps replayed under ``perf record``.

Replays steps saved by ``studies/mixing_layer_capture.py`` (the first ``steps`` of them,
``rounds`` times) with the kernel compiled afresh with line tables (``NUMBA_DEBUGINFO=1``,
a scratch numba cache), records the process with ``perf record`` (cpu-clock, 4 kHz) and
assigns each sample to the numba function whose compiled code holds it (every function of
``granlab.mixing.layer`` and ``granlab.mixing.markers``: its entry address and compiled
object, saved by the process) and to a source line (``addr2line -j .ltext`` on that
object).  Samples in no such function are counted on the code page that holds the most of
them, with the helpers defined there named (numba's reference counts, ``NRT_incref`` and
``NRT_decref``, and the overloads a debug build calls out of line).  The line tables cost
something: with them numba's ``min`` and ``max`` of two floats are calls to its overloads,
where the normal build inlines them as ``vminsd``/``vmaxsd``, so lines using them weigh
more here than in a run.

    NUMBA_NUM_THREADS=1 python studies/mixing_layer_lines.py CAPDIR [steps rounds lines]

Prints the samples by function, then the ``lines`` busiest lines (``reports/mixing_cost/README.md``).
Needs ``perf`` (and the permission to record the process), ``objdump``, ``nm`` and ``addr2line``.
"""

from __future__ import annotations

import collections
import glob
import os
import re
import subprocess
import sys
import tempfile
import time

SCRATCH = tempfile.mkdtemp(prefix="layer_lines_")
os.environ["NUMBA_DEBUGINFO"] = "1"
os.environ["NUMBA_CACHE_DIR"] = os.path.join(SCRATCH, "cache")  # compiled afresh: the objects are kept

import numba  # noqa: E402
import numpy as np  # noqa: E402

import granlab.mixing.layer as layer  # noqa: E402
import granlab.mixing.markers as markers  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mixing_layer_capture import NAMES  # noqa: E402
from mixing_layer_replay import MUTABLE  # noqa: E402


def _functions():
    """Each numba function of the layer and the markers: (name, entry address, its compiled object's path)."""
    out = {}
    for module in (layer, markers):
        for name, d in vars(module).items():
            if isinstance(d, numba.core.registry.CPUDispatcher) and d.overloads and name not in out:
                cres = next(iter(d.overloads.values()))
                path = os.path.join(SCRATCH, name + ".o")
                with open(path, "wb") as f:
                    f.write(cres.library._get_compiled_object())
                out[name] = (cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name), path)
    return out


def _helpers():
    """Entry addresses of the other functions the layer's and markers' compiled libraries define: {address: name}."""
    out = {}
    for module in (layer, markers):
        for d in vars(module).values():
            if isinstance(d, numba.core.registry.CPUDispatcher) and d.overloads:
                library = next(iter(d.overloads.values())).library
                for f in library._final_module.functions:
                    if f.is_declaration:
                        continue
                    try:
                        out[library.get_pointer_to_function(f.name)] = f.name
                    except Exception:  # a function the linked module no longer exports
                        pass
    return out


def _helper_name(mangled):
    """A readable name for a numba symbol: its dotted path (``numba.cpython.builtins.ol_max``) or the symbol."""
    parts, rest = [], mangled[3:] if mangled.startswith("_ZN") else ""
    while rest and rest[0].isdigit():
        k = 0
        while rest[k].isdigit():
            k += 1
        size = int(rest[:k])
        parts.append(rest[k:k + size])
        rest = rest[k + size:]
    return ".".join(p for p in parts if not p.startswith("_3c")) or mangled


def _regions(functions):
    """(start, size, name, object) of each function's code section in memory, from its entry and its symbol."""
    regions = []
    for name, (entry, path) in functions.items():
        size = int(re.search(r"\.ltext\s+([0-9a-f]+)", subprocess.run(["objdump", "-h", path], capture_output=True,
                                                                     text=True).stdout).group(1), 16)
        offset = 0
        for line in subprocess.run(["nm", path], capture_output=True, text=True).stdout.splitlines():
            parts = line.split()
            if len(parts) == 3 and parts[1] == "T" and name in parts[2] and not parts[2].startswith(("_ZN7cpython",
                                                                                                   "cfunc")):
                offset = int(parts[0], 16)
        regions.append((entry - offset, size, name, path))
    return sorted(regions)


def main():
    capdir = sys.argv[1]
    nsteps, rounds = (int(sys.argv[2]), int(sys.argv[3])) if len(sys.argv) > 3 else (10, 25)
    nlines = int(sys.argv[4]) if len(sys.argv) > 4 else 40
    steps = []
    for f in sorted(glob.glob(os.path.join(capdir, "step*.npz")))[:nsteps]:
        z = np.load(f)
        steps.append([z[n].item() if z[n].ndim == 0 else z[n] for n in NAMES])
    work = layer.LayerWork()
    for a in steps:  # compile, and the room the steps need
        layer.stratified_carry(*[x.copy() if n in MUTABLE else x for n, x in zip(NAMES, a)], work=work)
    regions = _regions(_functions())
    data = os.path.join(SCRATCH, "perf.data")
    perf = subprocess.Popen(["perf", "record", "-F", "4000", "-p", str(os.getpid()), "-o", data],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.5)
    for _ in range(rounds):
        for a in steps:
            layer.stratified_carry(*[x.copy() if n in MUTABLE else x for n, x in zip(NAMES, a)], work=work)
    perf.send_signal(2)
    perf.wait()
    ips = subprocess.run(["perf", "script", "-i", data, "-F", "ip"], capture_output=True, text=True).stdout.split()
    inside = collections.defaultdict(collections.Counter)
    for ip in ips:
        a = int(ip, 16)
        for start, size, name, path in regions:
            if start <= a < start + size:
                inside[(name, path)][a - start] += 1
                break
    lines = collections.Counter()
    for (name, path), c in inside.items():
        offsets = sorted(c)
        where = subprocess.run(["addr2line", "-e", path, "-j", ".ltext"] + [hex(o) for o in offsets],
                               capture_output=True, text=True).stdout.splitlines()
        for o, loc in zip(offsets, where):
            lines[(name, loc.split("/")[-1].split(" ")[0])] += c[o]
    # the reference counts: the busiest page of compiled code outside those functions
    dso = subprocess.run(["perf", "script", "-i", data, "-F", "ip,dso"], capture_output=True, text=True).stdout
    jit = collections.Counter()
    for row in dso.splitlines():
        parts = row.split()
        if len(parts) == 2 and "perf-" in parts[1]:  # compiled code (perf's map of anonymous code)
            a = int(parts[0], 16)
            if not any(start <= a < start + size for start, size, _, _ in regions):
                jit[a >> 12] += 1
    nrt = jit.most_common(1)[0][1] if jit else 0
    page = jit.most_common(1)[0][0] if jit else None
    on_page = sorted({_helper_name(name) for a, name in _helpers().items() if a >> 12 == page})
    total = sum(sum(c.values()) for c in inside.values()) + nrt
    print(f"{len(ips)} samples; {total} in the layer's and markers' functions and the reference counts")
    for v, name in sorted(((sum(c.values()), k[0]) for k, c in inside.items()), reverse=True):
        print(f"{100 * v / total:5.1f} %  {name}")
    print(f"{100 * nrt / total:5.1f} %  the busiest other compiled page, which holds: {', '.join(on_page) or '?'}")
    print("\nbusiest lines:")
    for (name, loc), v in lines.most_common(nlines):
        print(f"{100 * v / total:5.1f} %  {name:20s} {loc}")


if __name__ == "__main__":
    main()
