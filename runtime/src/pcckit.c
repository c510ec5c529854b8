/* pcckit C runtime: model-independent FK/IK solvers around one generated model (see pcckit.h).
 * The algorithms mirror pcckit.solvers (Python) step for step.
 *
 * This file is the runtime's one translation unit: it includes its units, in this order, with
 * their shared functions static (pcc_internal.h). */
#define PCC_UNITY 1

#include "pcc_core.c"     /* ABI, settings, the generated functions' dispatch */
#include "pcc_lm.c"       /* the Levenberg-Marquardt core */
#include "pcc_ik.c"       /* IK: starts, restarts, the resumable job */
#include "pcc_ik_lanes.c" /* IK in lanes: batches and restarts several at once */
#include "pcc_fk.c"       /* FK */
#include "pcc_maps.c"     /* tip pose, tendon lengths, pose errors, quaternions */
#include "pcc_est.c"      /* the shape's iterated EKF */
#include "pcc_fkf.c"      /* the FK filter */
