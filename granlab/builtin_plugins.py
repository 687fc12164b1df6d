"""granlab's own plugin: the built-in containers, schedules, solvers and species patterns, registered through the public hooks.

The plugin manager registers this module first, exactly as it then registers the entry
points of installed packages (``granlab.plugins.build_plugin_manager``).
"""

from __future__ import annotations

from .hookspecs import hookimpl
from .plugins import ContainerKind, ScheduleKind, SolverKind, SpeciesPatternKind


@hookimpl
def granlab_containers():
    from .containers import BUILTIN_CONTAINERS
    from .mesh import MeshContainer

    return [ContainerKind.of(cls) for cls in BUILTIN_CONTAINERS.values()] + [ContainerKind.of(MeshContainer)]


@hookimpl
def granlab_schedules():
    from .schedules import BUILTIN_SCHEDULES

    return [ScheduleKind.of(cls) for cls in BUILTIN_SCHEDULES.values()]


@hookimpl
def granlab_solvers():
    # the lazy loaders of granlab.solvers.BUILTIN_SOLVERS stay the list of built-in solvers
    from .solvers import BUILTIN_SOLVERS

    return [SolverKind(name=name, loader=loader) for name, loader in BUILTIN_SOLVERS.items()]


@hookimpl
def granlab_species_patterns():
    from .species import BUILTIN_PATTERNS

    return [SpeciesPatternKind.of(cls) for cls in BUILTIN_PATTERNS.values()]
