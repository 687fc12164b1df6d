"""Would a step where nothing slides pay to skip? The steps at rest of a scene, and the margin a skip would need.

    NUMBA_NUM_THREADS=1 python studies/solver_trials/rest_skip_margin.py SCENE [SECTION.KEY=VALUE ...]
    NUMBA_NUM_THREADS=1 python studies/solver_trials/rest_skip_margin.py pyramid_diag grid.n=60 rotation.revolutions=0.4

A rigid turn by an angle ``a`` changes every slope of a surface at rest by at most ``a``,
so a solver could skip the stability test while the steepest slope it last certified,
plus the turn since, stays below the angle of repose by a safety margin, and test again
once it does not. This runs a scene with ``newton`` and records at every step whether
its test certified the step at rest, the steepest quadrant slope the test left
(``rest.rest_level``), and whether the step moved material. It prints how many steps were
at rest, the least safety (degrees) that would never skip a step that moved material
(from each certified step to the first step after it that moved), and how many steps a
safety of 1, 2 and 3 degrees would skip, with the moved ones among them (0 where the skip
is exact).
"""

from __future__ import annotations

import math
import sys
import warnings

import numpy as np

from granlab.scene import load_scene
from granlab.simulation import build_run
from granlab.solvers.reduced import rest as R
from granlab.solvers.reduced import solver as S


def record(source: str, overrides: list[str]) -> tuple[float, list[dict]]:
    """(gamma, one row a step: up, moved, whether the test certified it at rest, the steepest slope it left)."""
    seen: dict = {}
    level, at_rest = R.rest_level, S.NewtonSolver._at_rest

    def levelled(*args):
        seen["steep"] = float(level(*args))
        return seen["steep"]

    def tested(self, model, nbr):
        result = at_rest(self, model, nbr)
        seen["rest"] = result is not None
        return result

    R.rest_level, S.NewtonSolver._at_rest = levelled, tested
    try:
        scene = load_scene(source, overrides)
        run = build_run(scene)
        fill = run.initial_fill.copy()
        rows = []
        for k in range(1, scene.n_steps + 1):
            up = np.asarray(scene.schedule.up(2 * math.pi * k / scene.steps_per_revolution), dtype=float)
            seen.clear()
            result = run.solver.step(fill, up)
            fill = result.fill
            rows.append({"up": up / np.linalg.norm(up), "moved": result.moved > 0, "rest": seen.get("rest", False),
                         "steep": seen.get("steep")})
    finally:
        R.rest_level, S.NewtonSolver._at_rest = level, at_rest
    return scene.gamma, rows


def turn(a: np.ndarray, b: np.ndarray) -> float:
    return math.acos(min(1.0, float(a @ b)))


def least_safety(gamma: float, rows: list[dict]) -> float:
    """The least margin (radians) that never skips a step that moved, from each certified step on."""
    repose = math.atan(gamma)
    need = -math.inf
    for k, row in enumerate(rows):
        if not row["rest"]:
            continue
        m = next((i for i in range(k + 1, len(rows)) if rows[i]["moved"]), None)
        if m is not None:
            need = max(need, repose - math.atan(row["steep"]) - turn(row["up"], rows[m]["up"]))
    return need


def skipped(gamma: float, rows: list[dict], safety: float) -> tuple[int, int]:
    """(steps a skip with ``safety`` would skip, how many of them moved material)."""
    repose = math.atan(gamma)
    count = moved = 0
    base = None
    for row in rows:
        if base is not None and base[0] + turn(base[1], row["up"]) + safety < repose:
            count += 1
            moved += row["moved"]
            continue
        base = (math.atan(row["steep"]), row["up"]) if row["rest"] else None
    return count, moved


def main(argv: list[str]) -> None:
    warnings.simplefilter("ignore")
    gamma, rows = record(argv[0], argv[1:])
    rest = sum(r["rest"] for r in rows)
    moved = sum(r["moved"] for r in rows)
    skips = ", ".join(f"{s} deg: {skipped(gamma, rows, math.radians(s))}" for s in (1, 2, 3))
    print(f"{' '.join(argv)}: {len(rows)} steps, {rest} certified at rest, {moved} moved material; least safety "
          f"{math.degrees(least_safety(gamma, rows)):.2f} deg; skipped (of them moved): {skips}")


if __name__ == "__main__":
    main(sys.argv[1:])
