"""One line on stderr when a run spends more than a moment compiling granlab's numba kernels.

granlab's solvers are numba kernels compiled on first use and cached on disk (numba's
``cache=True``: next to the sources in ``__pycache__``, or under ``NUMBA_CACHE_DIR``).
The first run of a fresh checkout, or the first after a change to a kernel's source,
compiles them: tens of seconds before the run's steps go at their usual pace, which looks
like a hang to someone who expected the few seconds the README quotes.  The command line
therefore says so, once a process, as soon as compiling has taken ``after`` seconds
(:data:`NOTICE_AFTER`): a short compile says nothing, and a run from a warm cache never
compiles (numba raises its ``numba:compile`` events only when it compiles, not when it loads
machine code from the cache).

The notice is the command line's (``granlab run``, ``granlab study``); the library itself
prints nothing, so :func:`enable` is called by :mod:`granlab.cli`, not on import.

:func:`enable` also registers :class:`CollectLess`: while numba compiles granlab's kernels,
Python's cyclic garbage collector runs a young-generation pass every
:data:`COMPILE_GC_THRESHOLD` allocations instead of every 700.  A compile allocates and
frees millions of small objects (numba's IR, types, llvmlite's IR builder), and each of the
collector's passes costs a pause, now and then a full pass over every object the imports
made too: with the default thresholds those pauses are a share of the compile's processor
time worth saving (``reports/cold_start/README.md`` measures it).  Nothing numba computes
depends on when garbage is collected, and the memory the compile's cycles hold until the
next pass is bounded by the threshold.
"""

from __future__ import annotations

import gc
import sys
import time

from numba.core import event

#: seconds of compiling granlab's kernels after which the notice is written
NOTICE_AFTER = 2.0

#: the notice (one line, stderr)
MESSAGE = ("granlab: compiling the solver's numba kernels (the first run after installing or changing granlab; "
           "they are cached for later runs, which start at once) ...")


class CompileNotice(event.Listener):
    """Writes ``message`` once, when compiling dispatchers of modules under ``package`` has taken ``after`` seconds.

    Time is counted from the start of an outermost compile (one a kernel starts while no
    other compiles) to its end; the check runs when a compile starts or ends, so the notice
    comes at the first boundary after the threshold (the kernels are many and each takes
    a second or less, so that is soon after).  ``write`` takes the line (default: stderr).
    """

    def __init__(self, package: str = "granlab", after: float = NOTICE_AFTER, message: str = MESSAGE,
                 write=None):
        self.package = package
        self.after = after
        self.message = message
        self.write = write or (lambda line: print(line, file=sys.stderr, flush=True))
        self.seconds = 0.0
        self.written = False
        self._depth = 0
        self._since = 0.0

    def _ours(self, ev) -> bool:
        dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", None) or ""
        return module == self.package or module.startswith(self.package + ".")

    def _check(self, now: float) -> None:
        running = now - self._since if self._depth else 0.0
        if not self.written and self.seconds + running >= self.after:
            self.written = True
            self.write(self.message)

    def on_start(self, ev):
        now = time.perf_counter()
        if self._depth == 0 and not self._ours(ev):
            return
        if self._depth == 0:
            self._since = now
        self._depth += 1
        self._check(now)

    def on_end(self, ev):
        if self._depth == 0:
            return
        now = time.perf_counter()
        self._depth -= 1
        if self._depth == 0:
            self.seconds += now - self._since
        self._check(now)


#: allocations between two young-generation passes of the garbage collector while granlab's kernels compile
COMPILE_GC_THRESHOLD = 50_000


class CollectLess(event.Listener):
    """Raises the garbage collector's first threshold to ``threshold`` while dispatchers of ``package`` compile.

    Set when an outermost compile of one of ``package``'s dispatchers starts (with what it
    compiles inside), set back to what it was when that compile ends; a threshold already
    above ``threshold`` is left as it is, and a disabled collector stays disabled.
    """

    def __init__(self, package: str = "granlab", threshold: int = COMPILE_GC_THRESHOLD):
        self.package = package
        self.threshold = threshold
        self._depth = 0
        self._saved = None

    def _ours(self, ev) -> bool:
        dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", None) or ""
        return module == self.package or module.startswith(self.package + ".")

    def on_start(self, ev):
        if self._depth == 0:
            if not self._ours(ev):
                return
            self._saved = gc.get_threshold()
            if self._saved[0] < self.threshold:
                gc.set_threshold(self.threshold, *self._saved[1:])
        self._depth += 1

    def on_end(self, ev):
        if self._depth == 0:
            return
        self._depth -= 1
        if self._depth == 0 and self._saved is not None:
            gc.set_threshold(*self._saved)
            self._saved = None


_installed: CompileNotice | None = None


def enable(after: float = NOTICE_AFTER) -> CompileNotice:
    """Register the notice and :class:`CollectLess` for this process (once; a second call returns the first notice)."""
    global _installed
    if _installed is None:
        _installed = CompileNotice(after=after)
        event.register("numba:compile", _installed)
        event.register("numba:compile", CollectLess())
    return _installed


__all__ = ["CollectLess", "CompileNotice", "enable", "COMPILE_GC_THRESHOLD", "NOTICE_AFTER", "MESSAGE"]
