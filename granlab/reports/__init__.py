"""The reports a study gets, written from the result store alone; each is a report kind registered as a plugin.

``[study] report = NAME`` names one; ``granlab study`` writes it at the end and ``granlab
report`` rewrites it (:func:`granlab.hookspecs.granlab_reports` has the writer's contract).
granlab's own kinds, registered by :mod:`granlab.builtin_plugins`:

- ``standard`` (:mod:`~granlab.reports.standard`): the periodic-regime diagnostics of each
  run, its pictures (:mod:`granlab.render`), plots (:mod:`~granlab.reports.plots`) and
  interactive 3-D view (:mod:`~granlab.reports.webview`), a sweep's table, and the mixing
  section of runs with species (:mod:`~granlab.reports.mixing`);
- ``bench`` (:mod:`~granlab.reports.bench`): work precision against the exact planes;
- ``stress`` (:mod:`~granlab.reports.stress`): soundness of runs at extreme parameters.

:mod:`~granlab.reports.html` is what they share: the page, its CSS, tables, number
formatting, JSON values and the atomic report folder.
"""
