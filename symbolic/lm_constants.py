"""Levenberg-Marquardt constants shared by the Python solvers (pcckit.runtime.lm, .ik) and the C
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
#: weight of |u - u_start| in the first, regularised phase of a position-only IK attempt
REGULARISATION = 1e-3
#: an IK attempt with |r|^2 / 2 above ABANDON_COST after ABANDON_ITER trial steps is given up for the
#: next start: near a zero-residual solution LM converges fast, so such an attempt is almost always
#: in a wrong basin
ABANDON_ITER = 10
ABANDON_COST = 1e-2

#: (C name, value, is an integer) in the order pcc_model.h lists them
C_CONSTANTS = (
    ("PCC_LM_IK_MU_INIT", IK_MU_INIT, False), ("PCC_LM_FK_LAMBDA", FK_LAMBDA, False),
    ("PCC_LM_LAMBDA_MIN", LAMBDA_MIN, False), ("PCC_LM_LAMBDA_MAX", LAMBDA_MAX, False),
    ("PCC_LM_DECREASE", DECREASE, False), ("PCC_LM_INCREASE", INCREASE, False),
    ("PCC_LM_SINGULAR", SINGULAR, False), ("PCC_LM_REGULARISATION", REGULARISATION, False),
    ("PCC_LM_ABANDON_ITER", ABANDON_ITER, True), ("PCC_LM_ABANDON_COST", ABANDON_COST, False),
)
