"""Levenberg-Marquardt constants shared by the Python solvers (pcckit.solvers.lm, .ik) and the C
runtime (one source: codegen writes them into pcc_model.h as PCC_LM_*)."""

from __future__ import annotations

#: IK: initial factor mu of the damping lambda = mu |r| (Fan and Yuan); about 1e-3 suits warm starts
IK_MU_INIT = 0.5
#: FK: the constant damping lambda
FK_LAMBDA = 1e-3
#: bounds of the damping: below LAMBDA_MIN it is held, above LAMBDA_MAX the run has stalled
LAMBDA_MIN = 1e-12
LAMBDA_MAX = 1e10
#: after an accepted trial step the damping factor is divided by DECREASE, after a rejected one
#: multiplied by INCREASE; a normal matrix that is not positive definite multiplies it by SINGULAR
DECREASE = 2.0
INCREASE = 4.0
SINGULAR = 10.0
#: a 6-DOF IK restart starts from the start table's row nearest the target's pose, closer than the
#: straight start: its damping factor starts at RESTART_DAMPING x the first attempt's
RESTART_DAMPING = 0.1
#: an IK step that would leave a section's bending bound outwards from a point on it is solved
#: again with HOLD_WEIGHT x (trace J^T J + lambda) added in that section's radial direction
HOLD_WEIGHT = 100.0
#: weight of |u - u_start| in the first, regularised phase of a position-only IK attempt
REGULARISATION = 1e-3
#: an IK attempt with |r|^2 / 2 above ABANDON_COST after ABANDON_ITER trial steps is given up for the
#: next start: near a zero-residual solution LM converges fast, so such an attempt is almost always
#: in a wrong basin
ABANDON_ITER = 10
ABANDON_COST = 1e-2
#: ... and so is one with PINNED_SECTIONS sections (all, with fewer) on their bending bounds and
#: |r|^2 / 2 above PINNED_COST after PINNED_ITER steps: from the straight start, most attempts that
#: end in a wrong basin have run into the bounds by then (scripts/bench_c.py, restarted targets)
PINNED_ITER = 5
#: a section is on its bending bound when |u_i| >= max_bending_i (1 - ON_BOUND_RTOL): where the
#: projection onto the bounds leaves it, to rounding in either precision
ON_BOUND_RTOL = 1e-6
PINNED_COST = 0.3
PINNED_SECTIONS = 2
#: a 6-DOF IK attempt at its step limit with |r|^2 / 2 below CLOSE_COST is converging slowly along a
#: curved valley, not stuck: it takes up to EXTEND_ITER x max_iter more steps (one attempt per
#: solve), each with half its geodesic acceleration added when that is at most GEODESIC_RATIO / 2
#: of the step (Transtrum and Sethna 2012)
CLOSE_COST = 1e-9
EXTEND_ITER = 1
GEODESIC_RATIO = 0.75

#: an IK solve that did not meet its tolerances ends at the nearest reachable pose found (C status
#: PCC_NEAREST, JSON status "nearest") when its first-order stationarity within the bounds,
#: |P J^T r| / (|J|_F |r|), is at most STATIONARY_TOL, or its projected gradient is at rounding level:
#: |P J^T r| <= |J|_F STATIONARY_ROUNDING eps (eps of the precision; float's rounding in J^T r is
#: about 1e-7 |J|); else it has failed
STATIONARY_TOL = 1e-6
STATIONARY_ROUNDING = 16

#: relative, per precision: FK flags a section whose alpha_i exceeds max_bending_i (1 + slack) as
#: beyond its bound (pcc_model.h: PCC_BOUND_SLACK, by PCC_FLOAT)
BOUND_SLACK = {"double": 1e-6, "float": 1e-4}

#: (C name, value, is an integer) in the order pcc_model.h lists them
C_CONSTANTS = (
    ("PCC_LM_IK_MU_INIT", IK_MU_INIT, False), ("PCC_LM_FK_LAMBDA", FK_LAMBDA, False),
    ("PCC_LM_LAMBDA_MIN", LAMBDA_MIN, False), ("PCC_LM_LAMBDA_MAX", LAMBDA_MAX, False),
    ("PCC_LM_DECREASE", DECREASE, False), ("PCC_LM_INCREASE", INCREASE, False),
    ("PCC_LM_SINGULAR", SINGULAR, False), ("PCC_LM_REGULARISATION", REGULARISATION, False),
    ("PCC_LM_ABANDON_ITER", ABANDON_ITER, True), ("PCC_LM_ABANDON_COST", ABANDON_COST, False),
    ("PCC_LM_PINNED_ITER", PINNED_ITER, True), ("PCC_LM_PINNED_COST", PINNED_COST, False),
    ("PCC_LM_PINNED_SECTIONS", PINNED_SECTIONS, True), ("PCC_LM_ON_BOUND_RTOL", ON_BOUND_RTOL, False),
    ("PCC_LM_CLOSE_COST", CLOSE_COST, False), ("PCC_LM_EXTEND_ITER", EXTEND_ITER, True),
    ("PCC_LM_GEODESIC_RATIO", GEODESIC_RATIO, False), ("PCC_LM_RESTART_DAMPING", RESTART_DAMPING, False),
    ("PCC_LM_HOLD_WEIGHT", HOLD_WEIGHT, False), ("PCC_LM_STATIONARY_TOL", STATIONARY_TOL, False),
    ("PCC_LM_STATIONARY_ROUNDING", STATIONARY_ROUNDING, False),
)
