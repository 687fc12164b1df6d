from importlib.metadata import version as _v
__version__ = "0.1.0"

from .hookspecs import hookimpl  # noqa: E402 - the marker plugin authors use: @granlab.hookimpl

__all__ = ["__version__", "hookimpl"]
