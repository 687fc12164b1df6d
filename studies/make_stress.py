"""Write the stress studies: studies/stress.toml (120 scenes) and studies/stress_smoke.toml (10 tiny ones).

    python studies/make_stress.py          # rewrites both files next to this script

The scenes cover the corners of the parameter space: gamma 0.05 to 3,
fill 0.02 to 0.98, 12 to 6000 steps a revolution, containers with aspect ratios up to 20
(a needle drum, a disc drum, a needle ellipsoid, a long box) and sharp corners (pyramid
apex, a slender pyramid, a cone, the V-blender's mitre, the bin blender's hopper), about
horizontal, tilted and wobbled axes and a biaxial sequence, 20 revolutions each.  The
values cycle with co-prime periods (12 containers, 6 schedules, 5 gammas, 7 fills, 10 time
steps), so that every container meets most of the extreme values.  The study is a zip
sweep of whole [container] and [rotation] tables (granlab.study: a sweep key naming a
section replaces it) with material, grid and output keys.

Grids: 24 cells along the longest side of a compact container, 120 along an aspect-20
one (6 cells across its short sides), 40 across the disc drum (2 cells thick: at 120 its
runs would hold most of the study's time).  None of the aspect-20 ones has a surface cell more
than 4.25 cells from a wall, so their slopes are "not measured".  A fill snapshot every
half revolution (41 a run).  The
solver is the scene default (``granlab study ... --set solver.kind=alg2`` for another).
"""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).resolve().parent

# (container table, cells along its longest side, the axes it is spun about: horizontal, tilted)
CONTAINERS = [
    ({"kind": "sphere", "radius": 0.5}, 24, ([0, 1, 0], [1, 2, 1])),
    ({"kind": "cylinder", "radius": 0.5, "length": 1.0}, 24, ([0, 1, 0], [1, 0, 0])),
    ({"kind": "cylinder", "radius": 0.05, "length": 2.0}, 120, ([0, 1, 0], [1, 0, 0])),   # needle drum, aspect 20
    # disc drum, aspect 20, 2 cells thick: at n = 120 (6 cells) the disc lying flat has 14,400 columns, and its 10
    # runs would hold most of the study's time
    ({"kind": "cylinder", "radius": 0.5, "length": 0.05}, 40, ([0, 1, 0], [1, 0, 0])),
    ({"kind": "ellipsoid", "a": 1.0, "b": 0.05, "c": 0.05}, 120, ([0, 1, 0], [1, 0, 1])),  # needle, aspect 20
    ({"kind": "box", "lx": 2.0, "ly": 0.1, "lz": 0.2}, 120, ([0, 1, 0], [1, 0, 0])),     # long box, aspect 20
    ({"kind": "box", "lx": 1.0, "ly": 1.0, "lz": 1.0}, 24, ([0, 1, 0], [1, 1, 1])),     # cube: corners
    ({"kind": "pyramid", "base": 1.0, "height": 1.0}, 24, ([1, 1, 0], [1, 0, 0])),      # apex, the paper's axes
    ({"kind": "pyramid", "base": 0.2, "height": 1.0}, 40, ([1, 0, 0], [1, 1, 1])),      # slender apex, aspect 5
    ({"kind": "cone", "radius": 0.5, "height": 1.0}, 24, ([1, 0, 0], [1, 1, 2])),
    ({"kind": "v_blender", "radius": 0.25, "length": 1.0, "angle": 80.0}, 32, ([0, 1, 0], [1, 2, 0])),
    ({"kind": "bin_blender"}, 24, ([1, 1, 0], [1, 0, 0])),
]

GAMMAS = [0.05, 0.3, 0.7, 1.5, 3.0]
FILLS = [0.02, 0.1, 0.3, 0.5, 0.7, 0.9, 0.98]
STEPS = [12, 36, 120, 360, 1200, 60, 24, 6000, 240, 120]
REVOLUTIONS = 20
#: the runs at 6000 steps a revolution turn this many revolutions (12,000 steps each, still the most of any run): at 20
#: they would hold three quarters of the study's steps
FINE_STEPS_REVOLUTIONS = 2


def schedule(i: int, axes) -> dict:
    """The i-th kind of motion: horizontal or tilted fixed axis, wobbled (rock, precess), a biaxial sequence."""
    horizontal, tilted = axes
    kind = i % 6
    if kind in (0, 3):
        return {"kind": "fixed_axis", "axis": horizontal}
    if kind in (1, 4):
        return {"kind": "fixed_axis", "axis": tilted}
    if kind == 2:
        return {"kind": "wobbled_axis", "axis": horizontal, "beta": 15.0, "ratio": 0.25, "mode": "rock"}
    if i % 12 == 5:
        return {"kind": "wobbled_axis", "axis": horizontal, "beta": 20.0, "ratio": 0.5, "mode": "precess"}
    return {"kind": "sequence", "segments": [{"axis": [0, 1, 0], "angle": 90.0}, {"axis": [1, 0, 0], "angle": 90.0}]}


def scenes(count: int = 120, revolutions: float = REVOLUTIONS, grid=None, steps=STEPS):
    """The scenes as (container, rotation, gamma, fill, n, every)."""
    out = []
    for i in range(count):
        container, n, axes = CONTAINERS[i % len(CONTAINERS)]
        rotation = schedule(i // len(CONTAINERS) + i, axes)
        spr = steps[i % len(steps)]
        if rotation["kind"] == "sequence":
            # a cycle turns 180 degrees: keep whole cycles and whole steps in each segment
            spr = max(4, spr - spr % 4)
        turns = min(revolutions, FINE_STEPS_REVOLUTIONS) if spr >= 6000 else revolutions
        rotation = {**rotation, "revolutions": turns, "steps_per_revolution": spr}
        gamma = GAMMAS[i % len(GAMMAS)]
        fill = FILLS[(i // 2) % len(FILLS)]
        every = max(1, spr // 2)
        out.append((container, rotation, gamma, fill, grid(n) if grid else n, every))
    return out


def toml_value(v) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float):
        return repr(v)
    return str(v)


def study_text(name: str, description: str, header: str, rows, solver: str | None) -> str:
    keys = "container, rotation, material.gamma, material.fill, grid.n, output.every"
    lines = [header.rstrip(), "", "[study]", f"name = {json.dumps(name)}", f"description = {json.dumps(description)}",
             'report = "stress"', "", "[container]", 'kind = "sphere"              # every run replaces it (sweep)', "",
             "[material]", "gamma = 0.7", "fill = 0.5", "", "[rotation]", 'kind = "fixed_axis"', "",
             "[grid]", "n = 24", ""]
    if solver:
        lines += ["[solver]", f"kind = {json.dumps(solver)}", ""]
    lines += ["[output]", "every = 10", "", "[sweep]", 'mode = "zip"', f'"{keys}" = [']
    for container, rotation, gamma, fill, n, every in rows:
        lines.append(f"  [{toml_value(container)}, {toml_value(rotation)}, {gamma!r}, {fill!r}, {n}, {every}],")
    lines.append("]")
    return "\n".join(lines) + "\n"


FULL_HEADER = """\
# Stress study: 120 scenes at the edges of the parameter space, 20 revolutions
# each (2 for the 12 at 6000 steps a revolution), written by `python
# studies/make_stress.py` (edit that script, not this file).
# gamma 0.05..3, fill 0.02..0.98, 12..6000 steps a revolution; sphere, drums (aspect 1 and
# 20 both ways), a needle ellipsoid and a long box (aspect 20), a cube, pyramids (the
# paper's and a slender one), a cone, the V- and bin blenders; horizontal, tilted and
# wobbled axes and a biaxial sequence.  24 cells along a compact container's longest
# side, 120 along an aspect-20 one (6 cells across), 40 across the disc drum (2 cells
# thick; at 120 its steps lying flat cost too much for a study this size).  The default solver.  The report
# lists every run with NaN/Inf, mass drift, fill out of bounds, a slope above gamma
# (where nothing flows, and anywhere), solver non-convergence, and its wall time
# (granlab/stress.py).
#
#   granlab study studies/stress.toml --jobs 2      # runs what is not stored, then the report
#   granlab stress studies/stress.toml              # the report again, from the store
#
# 120 runs: {steps} steps in all.  The 12 runs at 6000 steps a revolution turn 2
# revolutions (12,000 steps each), not 20: at 20 they would hold three quarters of the
# study's steps.  With alg2 the study is days; it is sized for newton.
"""

SMOKE_HEADER = """\
# The stress study's smoke subset (tests/test_stress.py runs it in the default suite):
# 10 scenes on small grids, written by `python studies/make_stress.py`.  gamma 0.05..3,
# fill 0.02..0.98, a sphere, an aspect-20 needle drum, a cube, the paper's pyramid and
# the V-blender, tilted and wobbled axes, 12..24 steps a revolution, 2 revolutions, the
# default solver (as the full study).  Three scenes (two spheres and the pyramid, n = 20
# and 24) are large enough for the slope measure (surface cells more than 4.25 cells
# from a wall).  About 30 s on 2 cores.
#
#   granlab study studies/stress_smoke.toml --store /tmp/stress_smoke
"""

SMOKE = [
    ({"kind": "sphere", "radius": 0.5}, {"kind": "fixed_axis", "axis": [1, 2, 1]}, 0.05, 0.5, 20, 12),
    ({"kind": "sphere", "radius": 0.5}, {"kind": "fixed_axis", "axis": [0, 1, 0]}, 3.0, 0.3, 24, 24),
    ({"kind": "cylinder", "radius": 0.05, "length": 2.0}, {"kind": "fixed_axis", "axis": [0, 1, 0]}, 0.7, 0.5, 120, 12),
    ({"kind": "box", "lx": 1.0, "ly": 1.0, "lz": 1.0},
     {"kind": "wobbled_axis", "axis": [0, 1, 0], "beta": 15.0, "ratio": 0.5, "mode": "rock"}, 0.7, 0.98, 8, 12),
    ({"kind": "box", "lx": 1.0, "ly": 1.0, "lz": 1.0}, {"kind": "fixed_axis", "axis": [1, 1, 1]}, 1.5, 0.02, 10, 12),
    ({"kind": "pyramid", "base": 1.0, "height": 1.0}, {"kind": "fixed_axis", "axis": [1, 1, 0]}, 0.7, 0.3, 24, 24),
    ({"kind": "pyramid", "base": 1.0, "height": 1.0},
     {"kind": "wobbled_axis", "axis": [1, 0, 0], "beta": 20.0, "ratio": 0.5, "mode": "precess"}, 0.3, 0.9, 8, 24),
    ({"kind": "v_blender", "radius": 0.25, "length": 1.0, "angle": 80.0}, {"kind": "fixed_axis", "axis": [0, 1, 0]},
     0.7, 0.3, 10, 24),
    ({"kind": "cone", "radius": 0.5, "height": 1.0}, {"kind": "fixed_axis", "axis": [1, 1, 2]}, 3.0, 0.7, 8, 12),
    ({"kind": "cylinder", "radius": 0.5, "length": 1.0},
     {"kind": "sequence", "segments": [{"axis": [0, 1, 0], "angle": 90.0}, {"axis": [1, 0, 0], "angle": 90.0}]},
     0.05, 0.98, 8, 12),
]


def smoke_rows(revolutions: float = 2):
    for container, rotation, gamma, fill, n, spr in SMOKE:
        yield (container, {**rotation, "revolutions": revolutions, "steps_per_revolution": spr}, gamma, fill, n,
               max(1, spr // 4))


def main() -> None:
    full = scenes()
    (HERE / "stress.toml").write_text(study_text(
        "stress", f"Stress: {len(full)} scenes over gamma 0.05-3, fill 0.02-0.98, 12-6000 steps a revolution, aspect "
                  "ratios up to 20, sharp corners, tilted and wobbled axes, 20 revolutions each (2 at 6000 steps a "
                  "revolution); default solver; sized for newton (days with alg2)",
        FULL_HEADER.format(steps=sum(r[1]["revolutions"] * r[1]["steps_per_revolution"] for r in full)), full, None),
        encoding="utf-8")
    (HERE / "stress_smoke.toml").write_text(study_text(
        "stress_smoke", "Stress smoke subset: 10 scenes at the extremes on small grids, 2 revolutions, default solver; "
                        "~30 s", SMOKE_HEADER, list(smoke_rows()), None), encoding="utf-8")


if __name__ == "__main__":
    main()
