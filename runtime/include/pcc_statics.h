/* Rod statics of one robot model in C (double): the disks and cosserat models of
 * pcckit.symbolic.mechanics, solved by Newton's method on their generated exact Jacobians.
 *
 * Every call takes a caller-owned pcc_statics_work (no allocation, no globals, so any number of
 * threads may each use their own). The work keeps the last LU factorisation of the Jacobian: with
 * settings.reuse_jacobian a warm-started solve reuses it, corrected by Broyden's good update after
 * every full step (Kelley's formulation on the kept LU factors), as long as each step at least
 * halves the residual, and refactors at the current point otherwise. Without it every step is an
 * exact Newton step. */
#ifndef PCC_STATICS_H
#define PCC_STATICS_H

#include <stddef.h>

#include "pcc_statics_model.h"

#ifdef __cplusplus
extern "C" {
#endif

enum { PCC_ST_DISKS = 0, PCC_ST_COSSERAT = 1 };

/* status codes */
#define PCC_ST_OK 0
#define PCC_ST_NOT_CONVERGED 1   /* the step budget ran out; the best iterate is returned */
#define PCC_ST_STEP_FAILED 2     /* no step along Newton's direction (down to 1e-6 of it) lowered |F|, or F
                                    is not finite: the iterate before it is returned */
#define PCC_ST_SINGULAR 3        /* the Jacobian is singular (or not finite) at the iterate returned */
#define PCC_ST_INVALID_INPUT (-1)
#define PCC_ST_INVALID_ARGUMENT (-2)
#define PCC_ST_EVAL_FAILED (-3)

#define PCC_ST_MAX_ITER_LIMIT 1000 /* settings.max_iter is clipped to this */

typedef struct {
    int max_iter;           /* Newton steps, <= PCC_ST_MAX_ITER_LIMIT */
    int reuse_jacobian;     /* 1: keep the factorisation between steps and calls while it contracts */
    double tol;             /* largest force (N) and moment (N m) imbalance accepted */
} pcc_statics_settings;

typedef struct {
    int status;             /* PCC_ST_OK when converged; else why the attempt kept ended */
    int iterations;         /* Newton steps */
    int jacobians;          /* exact Jacobians evaluated and factorised */
    double residual;        /* largest imbalance at the returned x */
} pcc_statics_info;

#define PCC_ST_NZ_MAX (PCC_ST_NX_MAX + PCC_ST_N_TENDONS) /* unknowns of the tendon-stretch problem */
#define PCC_ST_BROYDEN_MAX 16 /* Broyden updates on a kept factorisation before it is refreshed */

typedef struct {
    double J[PCC_ST_NZ_MAX * PCC_ST_NZ_MAX];   /* LU factors (column-major) of the last Jacobian */
    int piv[PCC_ST_NZ_MAX];
    int lu_method;                            /* problem the factors belong to (method, + 2 with stretch), -1: none */
    double r[PCC_ST_NZ_MAX], dx[PCC_ST_NZ_MAX], trial[PCC_ST_NZ_MAX], r_trial[PCC_ST_NZ_MAX], best[PCC_ST_NZ_MAX];
    double z[PCC_ST_NZ_MAX];
    double broyden[PCC_ST_BROYDEN_MAX][PCC_ST_NZ_MAX];  /* steps since the last factorisation */
    double broyden_norm2[PCC_ST_BROYDEN_MAX];
    double Jx[PCC_ST_NX_MAX * PCC_ST_NX_MAX];
    double J_tau[PCC_ST_NX_MAX * PCC_ST_N_TENDONS];
    double lengths[PCC_ST_N_TENDONS];
    double dl_dx[PCC_ST_N_TENDONS * PCC_ST_NX_MAX];
    double dl_dtau[PCC_ST_N_TENDONS * PCC_ST_N_TENDONS];
    const double *arg[PCC_ST_SZ_ARG];
    double *res[PCC_ST_SZ_RES];
    int iw[PCC_ST_SZ_IW];
    double w[PCC_ST_SZ_W];
} pcc_statics_work;

void pcc_statics_default_settings(pcc_statics_settings *settings);
void pcc_statics_init_work(pcc_statics_work *work);
int pcc_statics_n_unknowns(int method);
/* x (n_unknowns) in: the start (a previous solution, or pcc_statics_straight), out: the solution */
void pcc_statics_straight(int method, double *x);
int pcc_statics_solve(int method, const double *tensions, const double *tip_force, const double *tip_moment,
                      double *x, const pcc_statics_settings *settings, pcc_statics_work *work,
                      pcc_statics_info *info);
/* The shape for tendons that are springs: tension_j = stiffness max(0, l_j(x) - free_lengths_j)
 * (free_lengths: the length paid out plus the slack), solved for x and the tensions together.
 * x and tensions (N_TENDONS) in: the start, out: the solution. */
int pcc_statics_solve_stretch(int method, const double *free_lengths, double stiffness, const double *tip_force,
                              const double *tip_moment, double *x, double *tensions,
                              const pcc_statics_settings *settings, pcc_statics_work *work, pcc_statics_info *info);
/* disk frames at x: positions 3 x N_DISKS and rotations 3 x 3 N_DISKS, column-major, base excluded */
int pcc_statics_frames(int method, const double *x, const double *tensions, double *positions, double *rotations,
                       pcc_statics_work *work);
/* the balance F (n_unknowns) at x for the given loads, and its Jacobian dF/dx (n x n, column-major),
 * or NULL for F alone: what the stability check of pcckit.runtime.statics evaluates */
int pcc_statics_residual(int method, const double *x, const double *tensions, const double *tip_force,
                         const double *tip_moment, double *r, double *J, pcc_statics_work *work);
/* every tendon's path length at x, and d length / dx (N_TENDONS x n_unknowns, column-major), or NULL */
int pcc_statics_lengths(int method, const double *x, const double *tensions, double *lengths, double *dl_dx,
                        pcc_statics_work *work);
/* The stretch problem's Jacobian at (x, tensions) (as pcc_statics_solve_stretch builds it:
 * [[dF/dx, dF/dT], [-k a dl/dx, I - k a dl/dT]], a: the taut tendons), factorised and kept in the
 * work, where a warm-started solve_stretch with reuse_jacobian starts from it; PCC_ST_SINGULAR
 * when it is singular (the work then keeps none) */
int pcc_statics_factorise_stretch(int method, const double *free_lengths, double stiffness, const double *tip_force,
                                  const double *tip_moment, const double *x, const double *tensions,
                                  pcc_statics_work *work);
/* B := J^-1 B (n x ncols, column-major; n: the unknowns, plus the tendons with stretch) with the
 * factorisation the work keeps, of the last Jacobian factorised for that problem (its Broyden
 * corrections not applied); PCC_ST_INVALID_ARGUMENT when it keeps none of that problem */
int pcc_statics_kept_solve(int method, int stretch, double *B, int ncols, pcc_statics_work *work);

const char *pcc_statics_model_hash(void);
double pcc_statics_input_limit(void); /* PCC_ST_INPUT_LIMIT: larger inputs give PCC_ST_INVALID_INPUT */
size_t pcc_statics_work_size(void);
size_t pcc_statics_struct_size(int which); /* 0 settings, 1 info */

#ifdef __cplusplus
}
#endif

#endif /* PCC_STATICS_H */
