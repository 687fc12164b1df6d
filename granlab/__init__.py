from importlib.metadata import version as _v
__version__ = "0.1.0"

from .hookspecs import hookimpl  # noqa: E402 - the marker plugin authors use: @granlab.hookimpl

__all__ = ["__version__", "hookimpl", "open_study", "records"]


def __getattr__(name):
    """``granlab.open_study`` and ``granlab.records`` (granlab.results), imported on first use."""
    if name in ("open_study", "records"):
        from . import results

        return getattr(results, name)
    raise AttributeError(f"module 'granlab' has no attribute {name!r}")
