/* pcckit C runtime, FK: closed form per section, then the joint LM fit of every disk's tilt. */
#include "pcc_internal.h"

/* u2 with R(u2)^T a = b for unit a, b (eq. (6) in closed form; see pcckit.runtime.fk), and
 * g = R(u2)^T a by Rodrigues' formula (eq. (1): axis k = (-u_y, u_x, 0) / alpha). */
static void closed_form_section(const pcc_real *a, const pcc_real *b, pcc_real *u2, pcc_real *g) {
    pcc_real wx = b[0] - a[0], wy = b[1] - a[1], n = P_SQRT(wx * wx + wy * wy);
    pcc_real cc, sc, ax, bx, X, Y, h, alpha, cos_a, sin_a, k[3], kxa[3], ka;
    int j;
    if (n == PCC_R(0.0)) { u2[0] = u2[1] = PCC_R(0.0); copy(g, a, 3); return; }
    cc = wx / n;
    sc = wy / n;
    ax = cc * a[0] + sc * a[1];
    bx = cc * b[0] + sc * b[1];
    X = b[2] * a[2] + bx * ax;
    Y = b[2] * ax - bx * a[2];
    h = P_SQRT(X * X + Y * Y);
    alpha = P_ATAN2(Y, X);
    u2[0] = alpha * cc;
    u2[1] = alpha * sc;
    cos_a = h > PCC_R(0.0) ? X / h : PCC_R(1.0);
    sin_a = h > PCC_R(0.0) ? Y / h : PCC_R(0.0);
    k[0] = -sc; k[1] = cc; k[2] = PCC_R(0.0);
    kxa[0] = k[1] * a[2];
    kxa[1] = -k[0] * a[2];
    kxa[2] = k[0] * a[1] - k[1] * a[0];
    ka = k[0] * a[0] + k[1] * a[1];
    for (j = 0; j < 3; ++j) g[j] = a[j] * cos_a - kxa[j] * sin_a + (PCC_R(1.0) - cos_a) * ka * k[j];
}

/* angle between a and b (robust at all angles; series for nearly equal vectors) */
static pcc_real vector_angle(const pcc_real *a, const pcc_real *b) {
    pcc_real d[3], s[3], t;
    int i;
    for (i = 0; i < 3; ++i) { d[i] = a[i] - b[i]; s[i] = a[i] + b[i]; }
    t = dot(s, s, 3);
    if (t > PCC_R(0.0)) {
        t = P_SQRT(dot(d, d, 3) / t);
        if (t < PCC_R(1e-4)) return PCC_R(2.0) * t * (PCC_R(1.0) - t * t / PCC_R(3.0)); /* 2 atan t */
    }
    return PCC_R(2.0) * P_ATAN2(P_SQRT(dot(d, d, 3)), P_SQRT(dot(s, s, 3)));
}

#if PCC_IMU_MOUNTED
static const pcc_real imu_mounting[9 * NS] = PCC_IMU_MOUNTING;
#endif
/* the unit vector against gravity in the base frame: the recursion g_i = R_i^T g_{i-1} starts at it */
static const pcc_real up[3] = PCC_UP;

/* unit gravity direction in section i's end-disk frame from its IMU's roll and pitch: the third
 * row of eq. (3), turned by the IMU's mounting (g_disk = M g_imu) */
static void gravity_of(const pcc_real *roll_pitch, int i, pcc_real *g) {
    pcc_real r = roll_pitch[0], p = roll_pitch[1];
#if PCC_IMU_MOUNTED
    const pcc_real *M = imu_mounting + 9 * i;
    pcc_real gi[3];
    int j;
    gi[0] = -P_SIN(p);
    gi[1] = P_COS(p) * P_SIN(r);
    gi[2] = P_COS(p) * P_COS(r);
    for (j = 0; j < 3; ++j) g[j] = M[3 * j] * gi[0] + M[3 * j + 1] * gi[1] + M[3 * j + 2] * gi[2];
#else
    (void)i;
    g[0] = -P_SIN(p);
    g[1] = P_COS(p) * P_SIN(r);
    g[2] = P_COS(p) * P_COS(r);
#endif
}

int pcc_fk_solve_readings(const pcc_model *m, const pcc_settings *s, pcc_work *w, int n_readings,
                          const pcc_real *imu, pcc_real *u_out, pcc_info *info) {
    pcc_real *gm = w ? w->target : NULL, gp[3], R[9], gfit[3 * NS], gk[3];
    int i, j, k, st, it = 0, fitted = 0;
    if (!m || !s || !w || !imu || !u_out || !info || n_readings < 1 || s->fk_max_iter < 0 || s->paper_max_iter < 0)
        return PCC_ERR_ARGUMENT;
    info->status = PCC_ERR_INPUT;
    info->iterations = info->restarts = info->beyond_bounds = 0;
    info->position_error = info->orientation_error = info->residual = info->stationarity = PCC_R(0.0);
    zero(u_out, NU);
    if (!in_range(imu, 2 * NS * n_readings)) return PCC_ERR_INPUT;
    zero(gm, 3 * NS);
    for (k = 0; k < n_readings; ++k) /* the mean gravity direction of every disk */
        for (i = 0; i < NS; ++i) {
            gravity_of(imu + 2 * NS * k + 2 * i, i, gk);
            for (j = 0; j < 3; ++j) gm[3 * i + j] += gk[j];
        }
    if (n_readings > 1)
        for (i = 0; i < NS; ++i) {
            pcc_real n = P_SQRT(dot(gm + 3 * i, gm + 3 * i, 3));
            if (!(n > PCC_R(1e-6) * (pcc_real)n_readings)) return PCC_ERR_INPUT; /* readings cancel out */
            for (j = 0; j < 3; ++j) gm[3 * i + j] /= n;
        }
    if (s->algorithm == PCC_ALG_PAPER && !PCC_WITH_PAPER) return PCC_ERR_ARGUMENT;
    if (s->algorithm == PCC_ALG_PAPER) {
        pcc_real *zeta = w->u_trial, r3[3], J3[6];
        zero(zeta, NU);
        for (k = 1; k <= s->paper_max_iter; ++k) {
            pcc_real worst = PCC_R(0.0);
            copy(gp, up, 3);
            for (i = 0; i < NS; ++i) {
                pcc_real nr, ui[2], g2[3];
                if (call(w, F_FK_PAPER, zeta + 2 * i, gp, gm + 3 * i, r3, J3)) return PCC_ERR_EVAL;
                zeta[2 * i] -= PAPER_EPS * dot(J3, r3, 3);
                zeta[2 * i + 1] -= PAPER_EPS * dot(J3 + 3, r3, 3);
                nr = P_SQRT(dot(r3, r3, 3));
                if (nr > worst) worst = nr;
                ui[0] = zeta[2 * i] * P_SIN(zeta[2 * i + 1]);
                ui[1] = zeta[2 * i] * P_COS(zeta[2 * i + 1]);
                if (call(w, F_ROT, ui, NULL, NULL, R, NULL)) return PCC_ERR_EVAL;
                for (j = 0; j < 3; ++j) g2[j] = R[3 * j] * gp[0] + R[3 * j + 1] * gp[1] + R[3 * j + 2] * gp[2];
                copy(gp, g2, 3);
            }
            it = k;
            if (worst <= s->fk_tol) break;
        }
        for (i = 0; i < NS; ++i) {
            w->u[2 * i] = zeta[2 * i] * P_SIN(zeta[2 * i + 1]);
            w->u[2 * i + 1] = zeta[2 * i] * P_COS(zeta[2 * i + 1]);
        }
    } else {
        lm_problem prob;
        pcc_real res2 = PCC_R(0.0);
        copy(gp, up, 3);
        for (i = 0; i < NS; ++i) { /* g_i = R_i^T g_{i-1} */
            closed_form_section(gp, gm + 3 * i, w->u + 2 * i, gfit + 3 * i);
            copy(gp, gfit + 3 * i, 3);
            for (j = 0; j < 3; ++j) res2 += (gfit[3 * i + j] - gm[3 * i + j]) * (gfit[3 * i + j] - gm[3 * i + j]);
        }
        fitted = P_SQRT(res2) <= s->fk_tol; /* exact: no refinement needed */
        if (!fitted) {
            prob.mode = MODE_FK;
            prob.bounded = 0;
            prob.scaled = 0;
            prob.abandon = 0;
            prob.ptol = prob.otol = PCC_R(0.0);
            prob.rtol = s->fk_tol;
            prob.lambda_init = FK_LAMBDA;
            st = lm(m, w, &prob, s->fk_max_iter, &it);
            if (st == LM_ERROR) return PCC_ERR_EVAL;
        }
    }
    if (!fitted && call(w, F_IMU, w->u, NULL, NULL, gfit, NULL)) return PCC_ERR_EVAL;
    for (i = 0; i < NS; ++i) {
        pcc_real a = vector_angle(gfit + 3 * i, gm + 3 * i), alpha;
        if (a > info->orientation_error) info->orientation_error = a;
        alpha = P_SQRT(w->u[2 * i] * w->u[2 * i] + w->u[2 * i + 1] * w->u[2 * i + 1]);
        if (alpha > m->max_bending[i] * (PCC_R(1.0) + PCC_BOUND_SLACK)) ++info->beyond_bounds;
    }
    for (i = 0; i < 3 * NS; ++i) gm[i] -= gfit[i]; /* fit error of the mean direction */
    info->residual = P_SQRT(dot(gm, gm, 3 * NS));
    st = info->residual <= (s->algorithm == PCC_ALG_PAPER ? PCC_R(10.0) : PCC_R(1.0)) * s->fk_tol;
    if (n_readings > 1) { /* the residual over every reading, |g(u) - g_k| stacked */
        info->residual = PCC_R(0.0);
        for (k = 0; k < n_readings; ++k)
            for (i = 0; i < NS; ++i) {
                gravity_of(imu + 2 * NS * k + 2 * i, i, gk);
                for (j = 0; j < 3; ++j) info->residual += (gfit[3 * i + j] - gk[j]) * (gfit[3 * i + j] - gk[j]);
            }
        info->residual = P_SQRT(info->residual);
    }
    info->iterations = it;
    if (!all_finite(w->u, NU) || !all_finite(&info->residual, 1) || !all_finite(&info->orientation_error, 1)) {
        info->orientation_error = info->residual = PCC_R(0.0);
        info->beyond_bounds = 0;
        return info->status = PCC_ERR_EVAL;
    }
    copy(u_out, w->u, NU);
    info->status = st && !info->beyond_bounds ? PCC_OK : PCC_NOT_CONVERGED;
    return info->status;
}

int pcc_fk_solve(const pcc_model *m, const pcc_settings *s, pcc_work *w, const pcc_real *imu,
                 pcc_real *u_out, pcc_info *info) {
    return pcc_fk_solve_readings(m, s, w, 1, imu, u_out, info);
}

int pcc_fk_solve_batch(const pcc_model *m, const pcc_settings *s, pcc_work *w, int count,
                       const pcc_real *imu, pcc_real *u_out, pcc_info *info) {
    int k, worst = PCC_OK;
    if (count < 0 || !imu || !u_out || !info) return PCC_ERR_ARGUMENT;
    for (k = 0; k < count; ++k) {
        int st = pcc_fk_solve(m, s, w, imu + 2 * NS * k, u_out + NU * k, info + k);
        if (st < 0 && (worst >= 0 || st < worst)) worst = st;
        if (st > 0 && worst == PCC_OK) worst = st;
    }
    return worst;
}
