"""How the FMU tests compare floating-point results with the committed test vectors: a tolerance
relative to each value plus a small absolute one for values near zero, never an absolute one
alone, so a value in the thousands is held to the same number of digits as a value near one.

The committed vectors are written once, on one CPU. Another x86-64 CPU takes other code paths in
numpy's and glibc's math kernels (AVX-512 vs AVX2 builds of sin, exp, the BLAS dot products),
which change the last bits of a step's results; the closed loop feeds them back into the next
state, and the interior-point QP turns them into differences of its own convergence size. Both
grow with the value: in ``quadrotor_paper_weak_outward`` the relaxed QP's ``slack`` of 1476 to
2469 moved by 4e-9 (2e-12 relative) between an AVX-512 and an AVX2 machine after 200 steps.
"""

from __future__ import annotations

import numpy as np

# Re-running the Python reference on another CPU. Seen there: at most 2e-12 relative on large
# values (slack above), at most 3e-12 absolute on values below one (the robust unicycle's first
# QP answer). Both tolerances leave a margin of 300x or more, and a change to the reference
# math moves values by 1e-6 or more, so the check still catches it.
RERUN_RTOL = 1e-9
RERUN_ATOL = 1e-9

# The C filter FMUs against the Python values. The two QP solvers agree to ~1e-9 on the
# command (order one), so outputs get 1e-6 absolute (scaled by the input gain for d_hat, see
# output_tolerances). Values in the hundreds or thousands (slack, bound, d_hat.omega) also carry
# the last-bits differences above, relative to their size; RERUN_RTOL covers those.
FMU_ATOL = 1e-6
FMU_RTOL = RERUN_RTOL


def output_tolerances(model, header: list[str], rows: np.ndarray) -> dict[str, float]:
    """Absolute part of the FMU tolerance per column: ``FMU_ATOL`` on every output, ``d_hat``
    compared in command units. The observer integrates the applied command through g(x), so a
    1e-9 N difference between the two QP solvers' u_safe moves the quadrotor's d_hat.omega by
    ~2e-6 rad/s^2 (|g| = L / (sqrt(2) I_yy) = 2323)."""
    states = rows[:, [header.index(f"x.{s}") for s in model.state_names]]
    gain = np.abs(model.g(states)).max(axis=(0, 2))  # per state: largest input gain seen
    tol = {c: FMU_ATOL for c in header}
    for s, g in zip(model.state_names, gain):
        tol[f"d_hat.{s}"] = FMU_ATOL * max(1.0, float(g))
    return tol


def assert_close(
    actual, expected, *, rtol: float, atol, columns: list[str] | None = None, what: str = ""
) -> None:
    """Every ``|actual - expected| <= atol + rtol * |expected|`` (``atol`` a number or one per
    column). On failure the message names each failing column with its worst row, both values,
    and the tolerance there."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    if actual.shape != expected.shape:
        raise AssertionError(f"{what}: shape {actual.shape} != expected {expected.shape}")
    allowed = np.asarray(atol, dtype=float) + rtol * np.abs(expected)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.abs(actual - expected) / allowed
    same = (actual == expected) | (np.isnan(actual) & np.isnan(expected))  # also equal infinities
    ratio = np.where(same, 0.0, np.where(np.isnan(ratio), np.inf, ratio))  # NaN on one side fails
    if np.all(ratio <= 1.0):
        return
    table = ratio.reshape(len(ratio), -1) if ratio.ndim else ratio.reshape(1, 1)
    a2, e2 = actual.reshape(table.shape), expected.reshape(table.shape)
    allowed2 = allowed.reshape(table.shape)
    lines = []
    for j in np.flatnonzero((table > 1.0).any(axis=0)):
        i = int(np.argmax(table[:, j]))
        name = columns[j] if columns is not None else f"column {j}"
        lines.append(
            f"  {name}: row {i}: {float(a2[i, j])!r} vs {float(e2[i, j])!r} "
            f"(off by {abs(a2[i, j] - e2[i, j]):.3g}, allowed {allowed2[i, j]:.3g})"
        )
    raise AssertionError(
        f"{what}: {int((table > 1.0).sum())} values outside atol + rtol*|expected| "
        f"(rtol {rtol:g}); worst per column:\n" + "\n".join(lines)
    )
