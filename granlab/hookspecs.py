"""The hooks a granlab plugin implements: every one of them, with its documentation.

A plugin is a module (or any object) with functions marked ``@granlab.hookimpl`` whose
names are hooks below.  granlab's own containers, schedules, solvers and reports are registered
through these same hooks (``granlab.builtin_plugins``), before the plugins that installed
packages declare in the entry-point group ``granlab``::

    # pyproject.toml of a plugin package
    [project.entry-points.granlab]
    my_shapes = "my_shapes"          # the module that holds the hook implementations

    # my_shapes.py
    import granlab
    from granlab.plugins import ContainerKind

    @granlab.hookimpl
    def granlab_containers():
        return [ContainerKind.of(Torus)]

Each registry hook returns an iterable of registrations: named values that declare their
parameters (:class:`granlab.parameters.Parameter`: type, default, allowed range, one-line
doc).  Scene keys are validated from those declarations, and ``granlab plugins``
documents them.  A name registered twice, by whatever two plugins, is an error that names
both; a hook implementation whose name is not one of the hooks here fails loudly when
granlab loads the plugin (a misspelled hook would otherwise be silently ignored).
"""

from __future__ import annotations

import pluggy

#: the project name, which is also the entry-point group plugins are found in
PROJECT = "granlab"

hookspec = pluggy.HookspecMarker(PROJECT)
#: the marker plugin authors put on their hook implementations (``granlab.hookimpl``)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def granlab_containers():
    """Container shapes this plugin provides.

    Return an iterable of :class:`granlab.plugins.ContainerKind`.  A container kind has a
    ``name`` (the scene's ``container.kind``), a ``factory`` called with the scene's
    parameters as keywords, the ``parameters`` it declares, and a one-line ``doc``.
    ``ContainerKind.of(cls)`` reads all of it from a frozen dataclass whose fields are
    declared with :func:`granlab.parameters.parameter`.

    The factory returns a container: a hashable object (open fractions are cached on it)
    with ``inside(x, y, z) -> bool array`` (arrays of up to ~2 million points of any
    shape, broadcast together), ``volume`` (exact) and ``bounds`` (``(lower, upper)``
    3-vectors of the axis-aligned box the grid covers).  A container may say ``convex =
    True`` (every vertical line meets it in one segment at every orientation), which lets
    the ``newton`` solver skip its multi-segment bookkeeping.
    ``granlab.testing.check_container`` checks a new shape;
    ``docs/guide/writing-a-container.md`` is the guide.
    """


@hookspec
def granlab_schedules():
    """Rotation schedules this plugin provides.

    Return an iterable of :class:`granlab.plugins.ScheduleKind`.  The factory is called
    with the declared parameters (the scene's ``[rotation]`` keys besides ``kind``,
    ``revolutions`` and ``steps_per_revolution``) and returns a schedule: an object with
    ``orientation(t)`` (the 3x3 rotation from the container frame to the lab frame, lab z
    up, at rotation angle ``t`` in radians), ``up(t) = orientation(t).T @ e_z`` and
    ``period`` (the angle after which the orientation repeats, or None when it never
    does).  The orientation at t = 0 should be the identity: the material starts settled
    under gravity along the container frame's -z.  ``granlab.testing.check_schedule``
    checks a new schedule; ``docs/guide/writing-a-schedule.md`` is the guide.
    """


@hookspec
def granlab_solvers():
    """Eq. 14 solvers this plugin provides.

    Return an iterable of :class:`granlab.plugins.SolverKind`: a ``name`` (the scene's
    ``solver.kind``) and a ``loader``, a function of no arguments returning the solver
    class, called only when the solver is used (solvers compile kernels on import).  The
    class is built as ``Solver(grid, open_frac, gamma, container=..., **options)`` and
    stepped as ``solver.step(fill, up) -> StepResult`` (``granlab.solvers.base``).  Its
    parameters default to the fields of the class's ``Options`` dataclass.
    ``granlab.testing.check_solver`` checks a new solver; ``docs/guide/writing-a-solver.md``
    is the guide.
    """


@hookspec
def granlab_species_patterns():
    """Initial patterns of species (a scene's ``[species]`` section) this plugin provides.

    Return an iterable of :class:`granlab.plugins.SpeciesPatternKind`: a ``name`` (the
    scene's ``species.kind``), a ``factory`` called with the scene's parameters as
    keywords, the ``parameters`` it declares and a one-line ``doc``;
    ``SpeciesPatternKind.of(cls)`` reads them from a frozen dataclass, as for containers.
    The factory returns a pattern: an object with ``count`` (how many species, at most
    8), ``names`` (one string per species) and ``labels(points, fill)``, which returns
    the species (an integer in ``0..count-1``) of the material of each cell, given the
    cell centres ``points`` of shape (3, n) in the container frame and their settled
    fill (n,); parameters that make no pattern raise
    :class:`granlab.mixing.patterns.PatternError`.  ``granlab.mixing.patterns`` holds the
    built-in patterns; ``granlab.testing.check_species_pattern`` checks a new one, and
    ``docs/guide/writing-a-species-pattern.md`` is the guide.
    """


@hookspec
def granlab_reports():
    """Reports this plugin provides: what a study gets at the end of ``granlab study`` (``[study] report = NAME``).

    Return an iterable of :class:`granlab.plugins.ReportKind`: a ``name`` (the study's
    ``report``, and ``granlab report FILE --kind NAME``), a one-line ``doc``, a ``writer``
    and the ``parameters`` (options) it takes.  The writer is called as
    ``writer(study, store, out_dir, progress, **options)``: ``study`` a checked
    :class:`granlab.study.Study` (its ``runs`` are resolved scenes), ``store`` the
    :class:`granlab.store.Store` holding the runs (``store.key(scene)``,
    ``store.is_complete(key)``, ``store.open(key)`` gives a run's dataset), ``out_dir`` the
    folder to write or None (``reports/<study name>/`` in the working directory:
    :func:`granlab.reports.html.default_out_dir`), ``progress`` None or a callable taking
    one line of text, and the options checked against ``parameters`` (defaults filled in).
    It reads the store only (nothing is run), and returns the report's folder, or a
    :class:`granlab.plugins.ReportOutcome` (the folder, lines for the terminal, and whether
    the runs failed the report's checks: exit status 1).  :mod:`granlab.reports.html`
    writes the folder atomically and holds the page's skeleton and tables; a
    :class:`granlab.reports.html.ReportError` it raises is one error line.
    ``granlab.testing.check_report`` checks a new report kind;
    ``docs/guide/writing-a-report.md`` is the guide.
    """
