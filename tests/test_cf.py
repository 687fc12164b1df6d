"""The run dataset's CF-1.10 metadata, checked by the IOOS compliance checker (``cf:1.10`` suite).

The checker ships CF's standard-name table, so it runs offline.  One of its findings is
accepted, and only that one: its section 5.1 check expects any dimension *named*
``time`` to carry ``standard_name = "time"``, but CF standardises no variable names
(CF 1.3) and granlab's ``time`` is the rotation angle in rad (the time in units of
1/omega), which the ``time`` standard name, a time in time units, would mislabel.
"""

from __future__ import annotations

import json

import numpy as np
import xarray as xr
from compliance_checker import runner

#: the one accepted finding: section 5.1's guess from the dimension's name
NAME_HEURISTIC = "Coordinate variable 'time' should have standard_name='time', found: 'None'"


def check(path, tmp_path) -> dict:
    """The cf:1.10 suite's results of the netCDF file at ``path``: {priority: [result, ...]}."""
    runner.CheckSuite.load_all_available_checkers()
    out = tmp_path / "cf.json"
    runner.ComplianceChecker.run_checker(str(path), ["cf:1.10"], 0, "normal", output_filename=str(out),
                                         output_format="json")
    report = json.loads(out.read_text())["cf:1.10"]
    return {p: report[f"{p}_priorities"] for p in ("high", "medium", "low")}


def findings(results: dict) -> list[str]:
    return [f"{p}: {r['name']}: {m}" for p, rows in results.items() for r in rows for m in r["msgs"]]


def test_the_run_dataset_passes_the_cf_checker(tiny_run, tmp_path):
    path = tiny_run[0]
    results = check(path, tmp_path)
    unexpected = [f for f in findings(results) if not f.endswith(NAME_HEURISTIC)]
    assert unexpected == []
    points = sum(r["value"][0] for rows in results.values() for r in rows)
    possible = sum(r["value"][1] for rows in results.values() for r in rows)
    assert possible > 300 and possible - points <= 9  # the name heuristic's 9 points, nothing else


def test_cf_items_of_the_issue(tiny_run):
    import netCDF4

    with netCDF4.Dataset(tiny_run[0]) as nc:
        for name in nc.dimensions:
            if name in nc.variables:
                assert "_FillValue" not in nc[name].ncattrs(), name  # CF 2.5.1
        time = nc["time"]
        assert time.units == "rad" and "axis" not in time.ncattrs() and "standard_name" not in time.ncattrs()
        flag = nc["solver_converged"]
        assert list(flag.flag_values) == [0, 1] and flag.flag_values.dtype == flag.dtype == np.int8
        assert flag.flag_meanings == "not_converged converged"
        for name in nc.variables:
            assert "standard_name" not in nc[name].ncattrs(), name  # CF's table has none of granlab's quantities
    with xr.open_dataset(tiny_run[0]) as ds:
        assert ds.solver_converged.dtype == bool  # xarray still reads the flag back as a bool
