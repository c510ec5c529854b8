/* pcckit C runtime, IK in lanes: several jobs' evaluations and solves at once (batches and restarts). */
#include "pcc_internal.h"

/* the batch's status: PCC_OK when every row converged, else the worst (errors, then
 * PCC_NOT_CONVERGED, then PCC_NEAREST) */
static int worse(int worst, int st) {
    if (st < 0 && (worst >= 0 || st < worst)) return st;
    if (worst < 0 || st == PCC_OK) return worst;
    if (st == PCC_NOT_CONVERGED || worst == PCC_OK) return st;
    return worst;
}

#if PCC_WITH_LANES
/* The lanes' functions (pcc_lanes_<precision>.c): the AVX2 build of the same code where the
 * library has it and the CPU runs it; equal results either way. */
static int lanes_avx2(void) {
#if PCC_LANES_AVX2 && (defined(__x86_64__) || defined(__i386__)) && (defined(__GNUC__) || defined(__clang__))
    return __builtin_cpu_supports("avx2");
#else
    return 0;
#endif
}

static void normal_lanes(int avx2, const pcc_real *u, const pcc_real *p, const pcc_real *R, pcc_real *r, pcc_real *A,
                         pcc_real *g) {
#if PCC_LANES_AVX2
    if (avx2) { pccgen_ik_pose_normal_lanes_avx2(u, p, R, r, A, g); return; }
#endif
    (void)avx2;
    pccgen_ik_pose_normal_lanes(u, p, R, r, A, g);
}

static void ldl_lanes(int avx2, const pcc_real *A, const pcc_real *lam, const pcc_real *b, pcc_real *x, pcc_real *D) {
#if PCC_LANES_AVX2
    if (avx2) { pccgen_ldl_solve_lanes_avx2(A, lam, b, x, D); return; }
#endif
    (void)avx2;
    pccgen_ldl_solve_lanes(A, lam, b, x, D);
}

/* The lanes' buffers: PCC_LANES evaluation points with their targets, the normal equations there
 * and the damped systems, lane-interleaved. */
typedef struct {
    int avx2;
    pcc_real in_u[NU * PCC_LANES], in_p[3 * PCC_LANES], in_R[9 * PCC_LANES];
    pcc_real out_r[12 * PCC_LANES], out_A[NU * NU * PCC_LANES], out_g[NU * PCC_LANES];
    pcc_real sys_lam[PCC_LANES], sys_g[NU * PCC_LANES], du[NU * PCC_LANES], D[NU * PCC_LANES];
} lanes;

static void lanes_init(lanes *b) {
    memset(b, 0, sizeof *b); /* idle lanes evaluate stale, finite input */
    b->avx2 = lanes_avx2();
}

static void lanes_target(lanes *b, int l, const pcc_real *p_d, const pcc_real *R_d) {
    int i;
    for (i = 0; i < 3; ++i) b->in_p[i * PCC_LANES + l] = p_d[i];
    for (i = 0; i < 9; ++i) b->in_R[i * PCC_LANES + l] = R_d[i];
}

/* Serve j's requests that the lanes do not serve, until j waits for a 6-DOF evaluation or is done. */
static void job_serve_to_lanes(ik_job *j) {
    while (j->req == REQ_SOLVE || j->req == REQ_ACCEL || (j->req == REQ_EVAL && j->p->mode != MODE_POSE))
        job_serve(j);
}

/* Every job[l] that is not NULL waits for a 6-DOF evaluation (REQ_EVAL, MODE_POSE) of lane l's
 * target: the evaluations together, then the damped systems the jobs ask for together, each job
 * stepped as job_serve would. Afterwards each is at its next request. */
static void lanes_step(lanes *b, ik_job *const *job) {
    enum { L = PCC_LANES };
    int l, i, c;
    for (l = 0; l < L; ++l) {
        const pcc_real *restrict x;
        if (!job[l]) continue;
        x = job[l]->x;
        for (i = 0; i < NU; ++i) b->in_u[i * L + l] = x[i];
    }
    normal_lanes(b->avx2, b->in_u, b->in_p, b->in_R, b->out_r, b->out_A, b->out_g);
    for (l = 0; l < L; ++l) { /* each lane's evaluation; its damped system when it asks for one */
        ik_job *j = job[l];
        pcc_real *restrict er, *restrict eA, *restrict eg;
        if (!j) continue;
        er = j->er; eA = j->eA; eg = j->eg;
        for (i = 0; i < 12; ++i) er[i] = b->out_r[i * L + l];
        for (c = 0; c < NU; ++c) /* the lower triangle: all that ldl_solve reads */
            for (i = c; i < NU; ++i) eA[i + c * NU] = b->out_A[(i + c * NU) * L + l];
        for (i = 0; i < NU; ++i) eg[i] = b->out_g[i * L + l];
        job_evaluated(j, 1);
        if (j->req == REQ_SOLVE) { /* the system's matrix is out_A's column unless the trial was rejected */
            const pcc_real *restrict A = j->run.A, *restrict g = j->run.g;
            if (A != eA)
                for (c = 0; c < NU; ++c)
                    for (i = c; i < NU; ++i) b->out_A[(i + c * NU) * L + l] = A[i + c * NU];
            for (i = 0; i < NU; ++i) b->sys_g[i * L + l] = g[i];
            b->sys_lam[l] = j->lam;
        }
    }
    ldl_lanes(b->avx2, b->out_A, b->sys_lam, b->sys_g, b->du, b->D);
    for (l = 0; l < L; ++l) { /* each lane's solve */
        ik_job *j = job[l];
        if (j && j->req == REQ_SOLVE) {
            pcc_real *restrict x = j->run.du;
            int definite = 1;
            for (i = 0; i < NU; ++i) {
                if (!(b->D[i * L + l] > PCC_R(0.0))) definite = 0;
                x[i] = b->du[i * L + l];
            }
            job_solved(j, definite);
        }
    }
}

/* pcc_ik_solve_batch for 6-DOF targets: the jobs of PCC_LANES rows at a time, each in its own
 * work memory, their evaluations and damped solves served together; a lane whose job is done
 * takes the next row. Every row's result is pcc_ik_solve's from the straight start, bit for bit.
 * Stack: PCC_LANES pcc_work and the lane buffers. */
static int ik_batch_lanes(const pcc_model *m, const pcc_settings *s, int count, const pcc_real *p_d, const pcc_real *R_d,
                          pcc_real *u_out, pcc_info *info) {
    enum { L = PCC_LANES };
    pcc_work work[L];
    ik_job job[L], *busy[L];
    int row[L];
    lanes b;
    int next = 0, worst = PCC_OK, l, n;
    memset(work, 0, sizeof work); /* the lanes copy only the lower triangles of A: the rest stays zero */
    lanes_init(&b);
    for (l = 0; l < L; ++l) row[l] = -1;
    for (;;) {
        for (l = 0, n = 0; l < L; ++l) { /* idle lanes take rows; every busy lane's evaluation point */
            ik_job *j = &job[l];
            busy[l] = NULL;
            for (;;) { /* until the lane waits for a 6-DOF evaluation, or no row is left */
                while (row[l] < 0 && next < count) {
                    int k = next++, st = ik_prepare(m, s, &work[l], p_d + 3 * k, R_d + 9 * k, NULL, u_out + NU * k, info + k);
                    if (st != PCC_OK) { worst = worse(worst, st); continue; }
                    job_start(j, m, s, &work[l], 0, u_out + NU * k, info + k);
                    lanes_target(&b, l, p_d + 3 * k, R_d + 9 * k);
                    row[l] = k;
                }
                if (row[l] < 0) break;
                job_serve_to_lanes(j);
                if (j->req != REQ_DONE) break;
                worst = worse(worst, j->status); /* done without another 6-DOF evaluation: the next row */
                row[l] = -1;
            }
            if (row[l] < 0) continue;
            busy[l] = j;
            ++n;
        }
        if (!n) break;
        lanes_step(&b, busy);
        for (l = 0; l < L; ++l) /* lanes whose job is done become idle */
            if (busy[l] && busy[l]->req == REQ_DONE) {
                worst = worse(worst, busy[l]->status);
                row[l] = -1;
            }
    }
    return worst;
}

/* l as a lone attempt of j on w (whose target is j's): j's problems and settings, its own steps. */
static void job_lone(ik_job *l, const ik_job *j, pcc_work *w) {
    *l = *j;
    l->w = w;
    l->p = &l->prob;
    l->u_out = NULL; l->info = NULL;
    l->total = 0;
    l->extended_once = 0;
    l->alone = 1; l->speculate = 0;
}

/* Restart k of j as a lone attempt in l, on w: as job_attempt starts it (ranked on j's memory). */
static void job_start_attempt(ik_job *l, const ik_job *j, pcc_work *w, int k) {
    job_lone(l, j, w);
    l->attempt = k;
    copy(w->u, restart_start(j->m, j->w, 0, k), NU);
    job_run_attempt(l, k);
}

/* The end of a lone attempt, kept until the attempts before it have ended. */
typedef struct {
    int status, steps;
    pcc_real u[NU], r[12];
} attempt_end;

/* The restarts of j from j->attempt on (extend = 0), or its current attempt extended and the
 * restarts after it (extend = 1), PCC_LANES at a time, each as a lone attempt in its own work
 * memory (the current one in j's); their ends taken in order as job_run_ended takes them one by
 * one, so that j goes on (to its end, or to the polish) with the same state, steps and results.
 * A lane whose attempt has ended takes the next restart, up to LANE_WINDOW past the first that
 * has not ended, and none past one that converged. An attempt that could be extended waits in its
 * lane until the attempts before it have ended: it is extended when none of them was. Stack:
 * PCC_LANES pcc_work, LANE_WINDOW attempt ends and the lane buffers, on this path only. */
enum { LANE_WINDOW = 4 * PCC_LANES };
#if defined(__GNUC__) || defined(__clang__)
__attribute__((noinline))
#endif
PCC_INTERNAL void job_restarts_in_lanes(ik_job *j, int extend) {
    enum { L = PCC_LANES, IDLE = -1 };
    const pcc_model *m = j->m;
    pcc_work *w = j->w, work[L];
    ik_job lane[L], *busy[L];
    attempt_end ended[LANE_WINDOW];
    char have[LANE_WINDOW] = {0};
    int held[L]; /* the attempt each lane runs, or IDLE */
    lanes b;
    int l, next = j->attempt, limit = j->attempts;
    lanes_init(&b);
    for (l = 0; l < L; ++l) {
        zero(work[l].A, NU * NU); /* the lanes copy only the lower triangles of A: the rest stays zero */
        zero(work[l].A_trial, NU * NU);
        held[l] = IDLE;
        copy(work[l].target, w->target, 12);
        lanes_target(&b, l, w->target, w->target + 3);
    }
    if (extend) { /* the current attempt, on j's memory, as a lone attempt stopped to be extended */
        job_lone(&lane[0], j, w);
        job_done(&lane[0], ATTEMPT_PARKED);
        held[0] = next++;
    }
    for (;;) {
        for (l = 0; l < L; ++l) { /* the lanes' ended attempts into the window; extend or end the parked one in turn */
            ik_job *a = &lane[l];
            if (held[l] == IDLE || a->req != REQ_DONE) continue;
            if (a->status == ATTEMPT_PARKED) {
                if (held[l] != j->attempt) continue;
                if (!j->extended_once) { /* the solve's one extension */
                    j->extended_once = 1;
                    job_extend(a, job_extension(a));
                    job_step_from_iterate(a);
                    job_serve_to_lanes(a);
                } else {
                    job_run_ended(a);
                }
                if (a->req != REQ_DONE) continue;
            }
            {
                attempt_end *e = &ended[held[l] % LANE_WINDOW];
                e->status = a->status;
                e->steps = a->total;
                copy(e->u, a->w->u, NU);
                copy(e->r, a->w->r, 12);
                have[held[l] % LANE_WINDOW] = 1;
                if (a->status == LM_DONE && held[l] + 1 < limit) limit = held[l] + 1;
                held[l] = IDLE;
            }
        }
        while (have[j->attempt % LANE_WINDOW]) { /* the ended attempts, in order */
            attempt_end *e = &ended[j->attempt % LANE_WINDOW];
            pcc_real cost = dot(e->r, e->r, 12);
            have[j->attempt % LANE_WINDOW] = 0;
            j->total += e->steps;
            if (j->best_cost < PCC_R(0.0) || cost < j->best_cost) { j->best_cost = cost; copy(w->best, e->u, NU); }
            if (e->status == LM_DONE) {
                copy(w->u, e->u, NU);
                copy(w->r, e->r, 12);
                j->info->iterations = j->total;
                j->info->restarts = j->attempt;
                job_done(j, finish_ik(m, j->s, w, 0, w->u, 1, j->u_out, j->info));
                return;
            }
            if (++j->attempt == j->attempts) { /* every restart failed: the polish */
                job_attempt(j);
                return;
            }
        }
        for (l = 0; l < L; ++l) { /* idle lanes take the next restarts */
            if (held[l] == IDLE && next < limit && next - j->attempt < LANE_WINDOW) {
                job_start_attempt(&lane[l], j, &work[l], next);
                job_serve_to_lanes(&lane[l]);
                held[l] = next++;
            }
            busy[l] = held[l] != IDLE && lane[l].req == REQ_EVAL ? &lane[l] : NULL;
        }
        lanes_step(&b, busy);
        for (l = 0; l < L; ++l)
            if (busy[l]) job_serve_to_lanes(busy[l]);
    }
}
#endif

int pcc_ik_solve_batch(const pcc_model *m, const pcc_settings *s, pcc_work *w, int count,
                       const pcc_real *p_d, const pcc_real *R_d, pcc_real *u_out, pcc_info *info) {
    int k, worst = PCC_OK;
    if (count < 0 || !p_d || !u_out || !info) return PCC_ERR_ARGUMENT;
#if PCC_WITH_LANES
    if (count > 1 && m && s && w && R_d && s->algorithm != PCC_ALG_PAPER)
        return ik_batch_lanes(m, s, count, p_d, R_d, u_out, info);
#endif
    for (k = 0; k < count; ++k)
        worst = worse(worst, pcc_ik_solve(m, s, w, p_d + 3 * k, R_d ? R_d + 9 * k : NULL, NULL, u_out + NU * k, info + k));
    return worst;
}
