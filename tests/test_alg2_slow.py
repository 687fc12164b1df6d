"""The exact results at the validation grids (n = 32 and 48): minutes, so marked slow.

Run with ``python -m pytest -m slow``.  The bounds: the drum's and the
sphere's free surface within 1.5 degrees of the angle of repose at n = 32 and 1.0 at
n = 48, error falling with n, RMS from the plane at most 0.5 cell.
"""

import pytest

from granlab import verification as V

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("shape", ["cylinder", "sphere"])
@pytest.mark.parametrize("fill", [0.5, 0.3])
def test_plane_error_falls_with_n(shape, fill):
    errors = []
    for n, bound in ((32, 1.5), (48, 1.0)):
        r = V.plane_case(shape, n, fill)
        assert r.max_error_deg < bound, (n, r)
        assert r.max_rms_cells < 0.5, (n, r)
        assert r.mass_drift < 1e-12, (n, r)
        errors.append(r.max_error_deg)
    assert errors[1] < errors[0]


def test_exact_cases_at_n32():
    t = V.transient_case(32)
    assert t.rigid_error_deg < 0.5 and t.early_dissipation_ratio < 0.01 and t.steps_late <= 2
    c = V.creep_case(32)
    assert c.first_moved_fraction <= 1e-3 and c.later_max_change <= 1e-12
    k = V.cliff_case(32)
    assert 0.95 <= k.mean_slope_ratio <= 1.05 and k.max_step_ratio <= 1.05
    s = V.symmetry_case(32)
    assert s.max_asymmetry <= 0.01
    for r in (t, c, k, s):
        assert r.mass_drift < 1e-12
