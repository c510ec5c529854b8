/* pcckit C runtime, the Levenberg-Marquardt core: one run, stepped. */
#include "pcc_internal.h"

PCC_INTERNAL int n_rows(int mode) {
    switch (mode) {
    case MODE_FK: return 3 * NS;
    case MODE_POSE: return 12;
    case MODE_POS: return 3;
    default: return 3 + NU;
    }
}

/* r, J (column-major, n_rows x NU) at u into r and w->J */
static int residual_jacobian(pcc_work *w, int mode, const pcc_real *u, pcc_real *r) {
    int nr = n_rows(mode), i, j;
    pcc_real *J = w->J;
    if (mode == MODE_FK) return call(w, F_FK, u, w->target, NULL, r, J);
    if (mode == MODE_POS) return call(w, F_IK_POS, u, w->target, NULL, r, J);
    /* regularised: [r_pos; rho (u - anchor)], J = [J_pos; rho I]; J_pos rows 3 */
    if (call(w, F_IK_POS, u, w->target, NULL, w->tmp, w->Jp)) return PCC_ERR_EVAL;
    for (i = 0; i < 3; ++i) r[i] = w->tmp[i];
    for (i = 0; i < NU; ++i) r[3 + i] = REGULARISATION * (u[i] - w->anchor[i]);
    for (j = 0; j < NU; ++j) {
        for (i = 0; i < 3; ++i) J[i + j * nr] = w->Jp[i + j * 3];
        for (i = 0; i < NU; ++i) J[3 + i + j * nr] = i == j ? REGULARISATION : PCC_R(0.0);
    }
    return PCC_OK;
}

/* r, normal matrix A = J^T J and gradient g = J^T r at u (6-DOF IK: generated directly) */
PCC_INTERNAL int evaluate(pcc_work *w, int mode, const pcc_real *u, pcc_real *r, pcc_real *A, pcc_real *g) {
    int nr = n_rows(mode), j;
    if (mode == MODE_POSE) return call3(w, F_IK_NORMAL, u, w->target, w->target + 3, r, A, g);
    if (residual_jacobian(w, mode, u, r)) return PCC_ERR_EVAL;
    gram(w->J, nr, A);
    for (j = 0; j < NU; ++j) g[j] = dot(w->J + j * nr, r, nr);
    return PCC_OK;
}

/* |r_p| <= ptol and |r_R| <= otol (or |r| <= rtol), compared squared. */
static int is_done(const lm_problem *p, const pcc_real *r) {
    switch (p->mode) {
    case MODE_POSE: return dot(r, r, 3) <= p->ptol * p->ptol && dot(r + 3, r + 3, 9) <= p->otol * p->otol;
    case MODE_FK: return dot(r, r, 3 * NS) <= p->rtol * p->rtol;
    default: return dot(r, r, 3) <= p->ptol * p->ptol; /* MODE_POS; regularised: its position rows reach the target */
    }
}

/* The IK damping lambda = mu |r| (Fan and Yuan 2005): at a zero-residual solution it vanishes with
 * the residual, so LM converges fast even where J^T J is singular, as at the straight pose. */
static pcc_real damping(pcc_real mu, pcc_real cost) {
    pcc_real lam = mu * P_SQRT(PCC_R(2.0) * cost);
    return lam > LAMBDA_MIN ? lam : LAMBDA_MIN;
}



/* A run on w's buffers: iterate w->u, current (r, A, g) in w->r, w->A, w->g. */
PCC_INTERNAL void lm_start(lm_run *s, pcc_work *w, const lm_problem *p, int max_iter) {
    s->u = w->u; s->u_trial = w->u_trial; s->du = w->du;
    s->r = w->r; s->A = w->A; s->g = w->g; s->rt = w->r_trial; s->At = w->A_trial; s->gt = w->g_trial;
    s->lam = p->lambda_init;
    s->it = 0;
    s->max_iter = max_iter;
    s->status = LM_MAX_ITER;
}

/* Section i of u is on its bending bound (as the projection leaves it, to rounding): then its
 * |u_i|^2 in *sq. */
static int on_bound(const pcc_model *m, const pcc_real *u, int i, pcc_real *sq) {
    pcc_real r = m->max_bending[i] * (PCC_R(1.0) - PCC_LM_ON_BOUND_RTOL);
    *sq = u[2 * i] * u[2 * i] + u[2 * i + 1] * u[2 * i + 1];
    return *sq >= r * r;
}

/* Section i of u on its bending bound: 1 with its outward unit normal (n0, n1) = u_i / |u_i|. */
PCC_INTERNAL int bound_normal(const pcc_model *m, const pcc_real *u, int i, pcc_real *n0, pcc_real *n1) {
    pcc_real sq, nrm;
    if (!on_bound(m, u, i, &sq)) return 0;
    nrm = P_SQRT(sq);
    *n0 = u[2 * i] / nrm;
    *n1 = u[2 * i + 1] / nrm;
    return 1;
}

static int sections_on_bound(const pcc_model *m, const pcc_real *u) {
    pcc_real sq;
    int i, n = 0;
    for (i = 0; i < NS; ++i) n += on_bound(m, u, i, &sq);
    return n;
}

/* The phases of one step. lm_goes_on: 1 when the run takes another step from (r, A, g) at u, else
 * 0 (s->status). lm_lambda: the damping of its system (A + lambda I) du = g. lm_singular: that
 * system was not positive definite; 1 to try again with more damping. lm_trial: u_trial from du. */
PCC_INTERNAL int lm_goes_on(const pcc_model *m, const lm_problem *p, lm_run *s) {
    pcc_real gmax = PCC_R(0.0);
    int j;
    if (is_done(p, s->r)) { s->status = LM_DONE; return 0; }
    if (s->it >= s->max_iter) return 0;
    if (p->abandon) { /* far from any solution: restart */
        if (s->it == ABANDON_ITER && s->cost > ABANDON_COST) return 0;
        if (s->it == PINNED_ITER && s->cost > PINNED_COST && sections_on_bound(m, s->u) >= PINNED_SECTIONS) return 0;
    }
    for (j = 0; j < NU; ++j)
        if (P_FABS(s->g[j]) > gmax) gmax = P_FABS(s->g[j]);
    if (gmax < GRAD_TOL) { s->status = LM_STALLED; return 0; }
    return 1;
}

PCC_INTERNAL pcc_real lm_lambda(const lm_problem *p, const lm_run *s) { return p->scaled ? damping(s->lam, s->cost) : s->lam; }

PCC_INTERNAL int lm_singular(lm_run *s) {
    s->lam *= PCC_LM_SINGULAR;
    if (s->lam > LAMBDA_MAX) { s->status = LM_STALLED; return 0; }
    return 1;
}

PCC_INTERNAL void lm_trial(const pcc_model *m, const lm_problem *p, lm_run *s) {
    int i;
    for (i = 0; i < NU; ++i) s->u_trial[i] = s->u[i] - s->du[i];
    if (p->bounded) project(m, s->u_trial);
}

/* After (r, A, g) at u are known: 1 with the next trial point in u_trial, or 0 when the run ends
 * (s->status). */
static int lm_next(const pcc_model *m, const lm_problem *p, lm_run *s) {
    for (;;) {
        if (!lm_goes_on(m, p, s)) return 0;
        if (!ldl_solve(s->A, lm_lambda(p, s), s->g, s->du)) break;
        if (!lm_singular(s)) return 0; /* not positive definite */
    }
    lm_trial(m, p, s);
    return 1;
}

/* The run has ended: its last accepted (r, A, g) into w->r, w->A, w->g (the buffers may have swapped). */
PCC_INTERNAL void lm_settle(const lm_run *s, pcc_work *w, int nr) {
    if (s->r == w->r) return;
    copy(w->r, s->r, nr);
    copy(w->A, s->A, NU * NU);
    copy(w->g, s->g, NU);
}

/* After (rt, At, gt) at u_trial are known: accept or reject the trial; 0 when the run ends. */
PCC_INTERNAL int lm_take(const lm_problem *p, lm_run *s) {
    pcc_real cn, *tmp;
    ++s->it;
    cn = PCC_R(0.5) * dot(s->rt, s->rt, n_rows(p->mode));
    if (cn < s->cost && all_finite(s->u_trial, NU)) {
        copy(s->u, s->u_trial, NU);
        tmp = s->r; s->r = s->rt; s->rt = tmp;
        tmp = s->A; s->A = s->At; s->At = tmp;
        tmp = s->g; s->g = s->gt; s->gt = tmp;
        s->cost = cn;
        s->lam = s->lam / PCC_LM_DECREASE;
        if (s->lam < LAMBDA_MIN) s->lam = LAMBDA_MIN;
    } else {
        s->lam *= PCC_LM_INCREASE;
        if (s->lam > LAMBDA_MAX) { s->status = LM_STALLED; return 0; }
    }
    return 1;
}

/* Minimise |r|^2/2 from w->u; result in w->u, w->r, w->A, w->g. Mirrors pcckit.runtime.lm. */
PCC_INTERNAL int lm(const pcc_model *m, pcc_work *w, const lm_problem *p, int max_iter, int *iters) {
    int nr = n_rows(p->mode);
    lm_run s;
    lm_start(&s, w, p, max_iter);
    if (p->bounded) project(m, w->u);
    if (evaluate(w, p->mode, w->u, s.r, s.A, s.g)) return LM_ERROR;
    s.cost = PCC_R(0.5) * dot(s.r, s.r, nr);
    while (lm_next(m, p, &s)) {
        if (evaluate(w, p->mode, s.u_trial, s.rt, s.At, s.gt)) return LM_ERROR;
        if (!lm_take(p, &s)) break;
    }
    lm_settle(&s, w, nr);
    *iters += s.it;
    return s.status;
}
