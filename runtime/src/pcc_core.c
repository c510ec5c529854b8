/* pcckit C runtime, ABI, settings and the generated functions' dispatch. */
#include "pcc_internal.h"

typedef int (*casadi_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

static const pcc_model MODEL = {
    PCC_N_SECTIONS, PCC_NU, PCC_N_TENDONS, PCC_N_STARTS, PCC_TOTAL_LENGTH,
    PCC_SECTION_LENGTHS, PCC_MAX_BENDING, PCC_STARTS, PCC_START_LEAD, PCC_START_REST};

const pcc_model *pcc_default_model(void) { return &MODEL; }
unsigned long pcc_work_size(void) { return (unsigned long)sizeof(pcc_work); }
const char *pcc_model_name(void) { return PCC_MODEL_NAME; }
const char *pcc_model_hash(void) { return PCC_MODEL_SHA256; }
pcc_real pcc_input_limit(void) { return PCC_INPUT_LIMIT; }
int pcc_real_size(void) { return (int)sizeof(pcc_real); }

long pcc_struct_size(int index) {
    switch (index) {
    case 0: return (long)sizeof(pcc_settings);
    case 1: return (long)sizeof(pcc_info);
    case 2: return (long)sizeof(pcc_work);
    case 3: return (long)sizeof(pcc_pid_gains);
    case 4: return (long)sizeof(pcc_pid_state);
#ifdef PCC_QP_N
    case 5: return (long)sizeof(pcc_qp_settings);
    case 6: return (long)sizeof(pcc_qp_state);
#else
    case 5: case 6: return 0;
#endif
    case 7: return (long)sizeof(pcc_est_settings);
    case 8: return (long)sizeof(pcc_est_state);
    case 9: return (long)sizeof(pcc_fkf_settings);
    case 10: return (long)sizeof(pcc_fkf_state);
    default: return -1;
    }
}

void pcc_default_settings(pcc_settings *s) {
    if (!s) return;
    s->algorithm = PCC_ALG_DEFAULT;
    s->max_iter = 20;
    s->max_restarts = 12;
    s->paper_max_iter = 5000;
    s->fk_max_iter = 50;
    s->max_total_iter = 0;
    s->position_tol = DEFAULT_PTOL;
    s->orientation_tol = DEFAULT_OTOL;
    s->fk_tol = DEFAULT_FKTOL;
    s->lambda_init = LAMBDA_INIT;
}

/* ---- generated functions ------------------------------------------------------------------ */

static const struct {
    const char *name;
    casadi_fn fn;
    int n_in, n_out;
} FUNCS[] = {
    {"fk_residual", pccgen_fk_residual, 2, 2},
    {"fk_section_paper", PAPER_FN(pccgen_fk_section_paper), 3, 2},
    {"ik_pose_residual", pccgen_ik_pose_residual, 3, 2},
    {"ik_position_residual", pccgen_ik_position_residual, 2, 2},
    {"ik_paper", PAPER_FN(pccgen_ik_paper), 3, 2},
    {"tip_pose", pccgen_tip_pose, 1, 2},
    {"imu_gravity", pccgen_imu_gravity, 1, 1},
    {"tendon_lengths", pccgen_tendon_lengths, 1, 2},
    {"section_rotation", pccgen_section_rotation, 1, 1},
    {"ik_pose_normal", pccgen_ik_pose_normal, 3, 3},
    {"imu_attitude", ATTITUDE_FN(pccgen_imu_attitude), 1, 2},
    {"qp_data", OSQP_FN(pccgen_qp_data), 8, 5},
    {"qp_dense", CONTROL_FN(pccgen_qp_dense), 8, 4},
    {"ik_pose_accel", pccgen_ik_pose_accel, 2, 1},
    {"estimator_measurement", EST_FN(pccgen_estimator_measurement), 2, 2},
    {"estimator_tip", EST_FN(pccgen_estimator_tip), 1, 3},
};

/* the table above lists every generated function, in the order of enum pcc_function */
typedef char funcs_table_matches_enum[sizeof FUNCS / sizeof FUNCS[0] == PCC_FN_COUNT ? 1 : -1];

int pcc_n_functions(void) { return F_COUNT; }
const char *pcc_function_name(int i) { return (i >= 0 && i < F_COUNT) ? FUNCS[i].name : NULL; }

PCC_INTERNAL int call3(pcc_work *w, int f, const pcc_real *a0, const pcc_real *a1, const pcc_real *a2,
                 pcc_real *r0, pcc_real *r1, pcc_real *r2) {
    if (!FUNCS[f].fn) return PCC_ERR_ARGUMENT;
    w->arg[0] = a0;
    if (PCC_SZ_ARG > 1) w->arg[1 % PCC_SZ_ARG] = FUNCS[f].n_in > 1 ? a1 : NULL;
    if (PCC_SZ_ARG > 2) w->arg[2 % PCC_SZ_ARG] = FUNCS[f].n_in > 2 ? a2 : NULL;
    w->res[0] = r0;
    if (PCC_SZ_RES > 1) w->res[1 % PCC_SZ_RES] = FUNCS[f].n_out > 1 ? r1 : NULL;
    if (PCC_SZ_RES > 2) w->res[2 % PCC_SZ_RES] = FUNCS[f].n_out > 2 ? r2 : NULL;
    return FUNCS[f].fn(w->arg, w->res, w->iw, w->w, 0) ? PCC_ERR_EVAL : PCC_OK;
}

PCC_INTERNAL int call(pcc_work *w, int f, const pcc_real *a0, const pcc_real *a1, const pcc_real *a2,
                pcc_real *r0, pcc_real *r1) {
    return call3(w, f, a0, a1, a2, r0, r1, NULL);
}

int pcc_function_eval(pcc_work *w, int index, const pcc_real *const *in, pcc_real *const *out) {
    int i;
    if (!w || !in || !out || index < 0 || index >= F_COUNT || !FUNCS[index].fn) return PCC_ERR_ARGUMENT;
    for (i = 0; i < FUNCS[index].n_in; ++i) w->arg[i] = in[i];
    for (i = 0; i < FUNCS[index].n_out; ++i) w->res[i] = out[i];
    return FUNCS[index].fn(w->arg, w->res, w->iw, w->w, 0) ? PCC_ERR_EVAL : PCC_OK;
}

PCC_INTERNAL void project(const pcc_model *m, pcc_real *u) {
    int i;
    for (i = 0; i < NS; ++i) {
        pcc_real sq = u[2 * i] * u[2 * i] + u[2 * i + 1] * u[2 * i + 1], inner = PCC_R(0.999) * m->max_bending[i], nrm;
        if (sq <= inner * inner) continue; /* well inside: sqrt(sq) < max_bending without the square root */
        nrm = P_SQRT(sq);
        if (nrm > m->max_bending[i]) {
            pcc_real s = m->max_bending[i] / nrm;
            u[2 * i] *= s;
            u[2 * i + 1] *= s;
        }
    }
}

int pcc_to_alpha_beta(const pcc_real *u, pcc_real *ab) {
    int i;
    if (!u || !ab) return PCC_ERR_ARGUMENT;
    for (i = 0; i < NS; ++i) {
        pcc_real a = P_SQRT(u[2 * i] * u[2 * i] + u[2 * i + 1] * u[2 * i + 1]);
        ab[2 * i] = a;
        ab[2 * i + 1] = a > PCC_R(0.0) ? P_ATAN2(u[2 * i], u[2 * i + 1]) : PCC_R(0.0);
    }
    return PCC_OK;
}
