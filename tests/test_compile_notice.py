"""The command line's notice that it is compiling numba kernels: once, only past its threshold, only for granlab."""

from __future__ import annotations

import gc

import numba
from numba.core import event

from granlab.compile_notice import CollectLess, CompileNotice


def _fresh_kernels(count: int, module: str):
    """``count`` new numba dispatchers whose functions claim to live in ``module`` (each compiles on first call)."""
    kernels = []
    for k in range(count):
        namespace: dict = {}
        exec(f"def kernel_{k}(x):\n    return x * {k + 2} + 1\n", namespace)
        f = namespace[f"kernel_{k}"]
        f.__module__ = module
        kernels.append(numba.njit(f))
    return kernels


def _listen(notice, kernels):
    event.register("numba:compile", notice)
    try:
        for kernel in kernels:
            kernel(1.5)
    finally:
        event.unregister("numba:compile", notice)


def test_the_notice_is_written_once_however_many_kernels_compile():
    lines = []
    notice = CompileNotice(package="granlab_probe", after=0.0, write=lines.append)
    _listen(notice, _fresh_kernels(3, "granlab_probe.kernels"))
    assert lines == [notice.message]
    assert notice.seconds > 0.0


def test_no_notice_below_the_threshold_or_for_other_packages():
    lines = []
    slow = CompileNotice(package="granlab_probe", after=3600.0, write=lines.append)
    _listen(slow, _fresh_kernels(2, "granlab_probe.kernels"))
    assert lines == [] and slow.seconds > 0.0  # it counted the compile, and the hour is not up
    other = CompileNotice(package="granlab_probe", after=0.0, write=lines.append)
    _listen(other, _fresh_kernels(2, "granlab_probe_not.kernels"))  # a name that only starts like ours
    assert lines == [] and other.seconds == 0.0


class _Thresholds(event.Listener):
    """Records the garbage collector's thresholds when each compile starts and ends."""

    def __init__(self):
        self.seen = []

    def on_start(self, ev):
        self.seen.append(gc.get_threshold())

    def on_end(self, ev):
        self.seen.append(gc.get_threshold())


def _compile_with(listener, kernels):
    probe = _Thresholds()
    event.register("numba:compile", listener)
    event.register("numba:compile", probe)  # after the listener: sees what it set
    try:
        for kernel in kernels:
            kernel(1.5)
    finally:
        event.unregister("numba:compile", probe)
        event.unregister("numba:compile", listener)
    return probe.seen


def test_the_collector_runs_less_while_granlab_compiles_and_as_before_after():
    before = gc.get_threshold()
    assert before[0] < 10_000  # the test's premise: Python's default (700), not a raised one
    seen = _compile_with(CollectLess(package="granlab_probe", threshold=10_000),
                         _fresh_kernels(2, "granlab_probe.kernels"))
    assert gc.get_threshold() == before
    starts = seen[0::2]
    assert starts and all(t == (10_000,) + before[1:] for t in starts)
    assert seen[-1] == before  # the listener ahead of the probe set the threshold back when the compile ended


def test_other_packages_compile_with_the_collector_as_it_was():
    before = gc.get_threshold()
    seen = _compile_with(CollectLess(package="granlab_probe", threshold=10_000),
                         _fresh_kernels(2, "granlab_probe_not.kernels"))
    assert seen and all(t == before for t in seen)
    assert gc.get_threshold() == before
