"""The C port of the robust quadrotor configuration (fmu_src/src/robust.c) against
dobcbf.robust: certificate value, worst-case successor and the filter decision, on random states
inside and outside the certified set (ctypes, the same shared library as the QP checks)."""

from __future__ import annotations

import numpy as np
import pytest
from qp_lib import CRobust

from dobcbf.models import Quadrotor2D
from dobcbf.robust import filter_inputs, robust_filter


@pytest.fixture(scope="module", params=[1, 3], ids=["loss_intervals=1", "loss_intervals=3"])
def pair(fmu_build, request):
    filt = robust_filter(Quadrotor2D(), loss_intervals=request.param)
    return filt, CRobust(fmu_build.qp_library, filt)


def random_states(rng, size, spread=1.0):
    return np.column_stack(
        [
            rng.uniform(-0.85, 0.85, (size, 2)) * spread,
            rng.uniform(-0.7, 0.7, size),
            rng.uniform(-2.0, 2.0, (size, 2)) * spread,
            rng.uniform(-6.0, 6.0, size),
        ]
    )


def test_certificate_and_successor_values_agree(pair):
    filt, c = pair
    rng = np.random.default_rng(1)
    xs = random_states(rng, 3000)
    T = rng.uniform(0.0, 4.0, 3000)
    M = rng.uniform(-0.5, 0.5, 3000)
    np.testing.assert_allclose([c.value(x) for x in xs], filt.cert.value(xs), rtol=0, atol=1e-12)
    want = filt.cert.successor_value(xs, T, M)
    got = np.array([c.successor_value(x, t, m) for x, t, m in zip(xs, T, M)])
    assert np.array_equal(np.isinf(got), np.isinf(want))  # +inf: leaves the attitude envelope
    finite = np.isfinite(want)
    assert finite.sum() > 500
    np.testing.assert_allclose(got[finite], want[finite], rtol=0, atol=1e-12)


def test_filter_decisions_agree(pair):
    filt, c = pair
    rng = np.random.default_rng(2)
    xs = np.vstack([filt.sample_certified(rng, 800), random_states(rng, 1200)])
    u_rl = rng.uniform(-0.5, 2.5, (len(xs), 2))
    u_ref, status_ref, slack_ref = filter_inputs(filt, xs, u_rl)
    seen = {}
    for x, u, want_u, want_status, want_slack in zip(xs, u_rl, u_ref, status_ref, slack_ref):
        status, got_u, slack = c.filter(x, u)
        assert status == want_status, (x, u)
        np.testing.assert_allclose(got_u, want_u, rtol=0, atol=1e-12)
        assert slack == pytest.approx(want_slack, abs=1e-12) or slack == want_slack == np.inf
        seen[status] = seen.get(status, 0) + 1
    assert min(seen.get(s, 0) for s in ("unchanged", "solved", "infeasible_relaxed")) > 50, seen


def test_bad_design_parameters_are_rejected_by_name(fmu_build):
    from dobcbf.robust import RobustParams

    filt = robust_filter(Quadrotor2D())
    filt.params = RobustParams(alpha_rot=4000.0)  # needs more than u_max on one rotor
    with pytest.raises(ValueError, match="alpha_rot"):
        CRobust(fmu_build.qp_library, filt)
