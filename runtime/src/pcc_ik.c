/* pcckit C runtime, IK: starts, restarts and the solve as a resumable job. */
#include "pcc_internal.h"

/* The angle of a rotation whose |R - I|_F is 2 sqrt(2) d (accurate for small angles); NaN stays NaN. */
PCC_INTERNAL pcc_real chord_angle(pcc_real d) { return PCC_R(2.0) * P_ASIN(d > PCC_R(1.0) ? PCC_R(1.0) : d); }

/* First-order stationarity of |r|^2 / 2 at u within the bending bounds, into *kappa:
 * |P g| / (sqrt(trace A) |r|), g = J^T r, A = J^T J, P g = g without its outward radial part on a
 * section at its bound whose descent direction -g points outwards (the bound's multiplier takes
 * it): 0 at a stationary point of the bounded problem, at most 1; 1 when r or A is zero or not
 * finite. Returns 1 when u is stationary to STATIONARY_TOL or to rounding:
 * |P g| <= sqrt(trace A) (STATIONARY_TOL |r| + PCC_LM_STATIONARY_ROUNDING eps). */
static int stationary(const pcc_model *m, const pcc_real *u, int nr, const pcc_real *r, const pcc_real *A,
                      const pcc_real *g, pcc_real *kappa) {
    pcc_real pg[NU], tr = PCC_R(0.0), rn = P_SQRT(dot(r, r, nr)), pgn, den;
    int i;
    copy(pg, g, NU);
    for (i = 0; i < NU; ++i) tr += A[i + i * NU];
    for (i = 0; i < NS; ++i) {
        pcc_real n0, n1, gn;
        if (!bound_normal(m, u, i, &n0, &n1)) continue;
        gn = n0 * pg[2 * i] + n1 * pg[2 * i + 1];
        if (gn < PCC_R(0.0)) { pg[2 * i] -= gn * n0; pg[2 * i + 1] -= gn * n1; }
    }
    tr = P_SQRT(tr);
    pgn = P_SQRT(dot(pg, pg, NU));
    den = tr * rn;
    *kappa = PCC_R(1.0);
    if (!(den > PCC_R(0.0)) || !all_finite(&den, 1) || !all_finite(&pgn, 1)) return 0;
    *kappa = pgn / den;
    return pgn <= tr * (STATIONARY_TOL * rn + PCC_LM_STATIONARY_ROUNDING * EPSILON);
}

/* Errors of u from its IK residual r (eq. (10) weighted, see pcckit.symbolic.functions):
 * position error = l |r_p|, orientation angle = 2 asin(|R - R_d|_F / (2 sqrt 2)), |R - R_d|_F = sqrt 2 |r_R|. */
PCC_INTERNAL int finish_ik(const pcc_model *m, const pcc_settings *s, pcc_work *w, int pos_only, const pcc_real *u,
                     int have_r, pcc_real *u_out, pcc_info *info) {
    pcc_real d;
    if (!have_r) {
        int st = pos_only ? call(w, F_IK_POS, u, w->target, NULL, w->r, w->J)
                          : call(w, F_IK_POSE, u, w->target, w->target + 3, w->r, w->J);
        if (st) return PCC_ERR_EVAL;
    }
    info->position_error = m->total_length * P_SQRT(dot(w->r, w->r, 3));
    if (pos_only) {
        info->orientation_error = PCC_R(0.0);
        info->residual = info->position_error / m->total_length;
    } else {
        d = P_SQRT(dot(w->r + 3, w->r + 3, 9)) / PCC_R(2.0);
        info->orientation_error = chord_angle(d);
        info->residual = P_SQRT(dot(w->r, w->r, 12));
    }
    if (!all_finite(u, NU) || !all_finite(&info->position_error, 1) || !all_finite(&info->orientation_error, 1) ||
        !all_finite(&info->residual, 1)) {
        info->position_error = info->orientation_error = info->residual = PCC_R(0.0);
        return info->status = PCC_ERR_EVAL;
    }
    copy(u_out, u, NU);
    info->status = (info->position_error <= s->position_tol && info->orientation_error <= s->orientation_tol)
                       ? PCC_OK : PCC_NOT_CONVERGED;
    if (info->status == PCC_NOT_CONVERGED) {
        if (evaluate(w, pos_only ? MODE_POS : MODE_POSE, u_out, w->r, w->A, w->g)) return info->status;
        if (stationary(m, u_out, pos_only ? 3 : 12, w->r, w->A, w->g, &info->stationarity)) info->status = PCC_NEAREST;
    }
    return info->status;
}

static int ik_paper(const pcc_model *m, const pcc_settings *s, pcc_work *w, int pos_only,
                    pcc_real *u_out, pcc_info *info) {
    /* Algorithm 2 in (alpha, beta): xi -= mu J^T e, J = de/dxi; e = vec(T_d - T), its translation
     * rows in the paper's unit (PCC_PAPER_LENGTH_UNIT m), the tolerance in metres */
    pcc_real *xi = w->u_trial, *e = w->r, *J = w->J;
    int k, i, j, st;
    pcc_to_alpha_beta(w->u, xi);
    for (k = 1; k <= s->paper_max_iter; ++k) {
        if (call(w, F_IK_PAPER, xi, w->target, w->target + 3, e, J)) return PCC_ERR_EVAL;
        if (pos_only) zero(e, 9);
        if (P_SQRT(dot(e + 9, e + 9, 3)) * PCC_PAPER_LENGTH_UNIT <= s->position_tol &&
            P_SQRT(dot(e, e, 9)) / (PCC_R(2.0) * P_SQRT(PCC_R(2.0))) <= s->orientation_tol / PCC_R(2.0))
            break;
        for (j = 0; j < NU; ++j) xi[j] -= PAPER_MU * dot(J + j * 12, e, 12);
        info->iterations = k;
    }
    for (i = 0; i < NS; ++i) {
        w->best[2 * i] = xi[2 * i] * P_SIN(xi[2 * i + 1]);
        w->best[2 * i + 1] = xi[2 * i] * P_COS(xi[2 * i + 1]);
    }
    st = finish_ik(m, s, w, pos_only, w->best, 0, u_out, info);
    return st;
}

/* The target's features in the ranking's order, as the start table's
 * (pcckit.symbolic.functions.ik_start_features, RANK_ORDER). */
static const unsigned char rank_order[12] = PCC_RANK_ORDER;
typedef char pcc_start_rows_fit_unsigned_short[PCC_N_STARTS <= 65535 ? 1 : -1];
enum { NEAR_BLOCK = 64 }; /* rows next_start lists at a time */
typedef char pcc_rank_lead_is_six[PCC_RANK_LEAD == 6 ? 1 : -1];

static void target_features(const pcc_model *m, const pcc_work *w, pcc_real *t) {
    int i;
    for (i = 0; i < 12; ++i) {
        int f = rank_order[i];
        t[i] = f < 3 ? w->target[f] / m->total_length : PCC_ORIENTATION_WEIGHT * w->target[f];
    }
}

/* c[k] = the sum of (q[i][k] - t[i])^2 over the first n (3 or 6) features, in order. */
static void lead_costs(const pcc_real (*restrict q)[PCC_N_STARTS], const pcc_real *t, int n, pcc_real *restrict c) {
    const pcc_real t0 = t[0], t1 = t[1], t2 = t[2], t3 = t[3], t4 = t[4], t5 = t[5];
    int k;
    if (n == 3)
        for (k = 0; k < PCC_N_STARTS; ++k)
            c[k] = (q[0][k] - t0) * (q[0][k] - t0) + (q[1][k] - t1) * (q[1][k] - t1) + (q[2][k] - t2) * (q[2][k] - t2);
    else
        for (k = 0; k < PCC_N_STARTS; ++k)
            c[k] = (q[0][k] - t0) * (q[0][k] - t0) + (q[1][k] - t1) * (q[1][k] - t1) + (q[2][k] - t2) * (q[2][k] - t2) +
                   (q[3][k] - t3) * (q[3][k] - t3) + (q[4][k] - t4) * (q[4][k] - t4) + (q[5][k] - t5) * (q[5][k] - t5);
}

/* w->start_cost[k] = |r|^2 of the weighted eq. (10) residual at start row k's tip pose, its
 * squares summed in the ranking's order (pcckit.symbolic.functions.restart_rows): the first
 * PCC_RANK_LEAD of them (the position's alone, and then complete, for a position-only target);
 * next_start completes a row's sum when the row could be nearest. One pass per feature over the
 * feature-major part of the table, which the compiler vectorises. */
static void start_costs(const pcc_model *m, pcc_work *w, int pos_only) {
    pcc_real t[12];
    target_features(m, w, t);
    lead_costs(m->start_lead, t, pos_only ? 3 : PCC_RANK_LEAD, w->start_cost);
    memset(w->start_state, pos_only ? 1 : 0, PCC_N_STARTS);
}

/* Row i's complete cost: the rest of its squares added in order, once. */
static pcc_real complete_cost(const pcc_model *m, pcc_work *w, const pcc_real *t, int i) {
    if (w->start_state[i] == 0) {
        const pcc_real *q = m->start_rest[i];
        pcc_real acc = w->start_cost[i];
        int j;
        for (j = 0; j < 12 - PCC_RANK_LEAD; ++j) {
            pcc_real e = q[j] - t[PCC_RANK_LEAD + j];
            acc += e * e;
        }
        w->start_cost[i] = acc;
        w->start_state[i] = 1;
    }
    return w->start_cost[i];
}

/* The start row of restart k >= 1, marked used: the unused row of lowest cost (ties: lowest row)
 * for k <= 2 and odd k, else the lowest unused row, so that the restarts mix the target's nearest
 * rows with rows spread over the table (pcckit.symbolic.functions.restart_rows). A used row's cost
 * is +infinity. A row's partial cost bounds its complete cost from below, so the row of lowest
 * partial cost, completed, bounds the nearest: only the rows whose partial cost does not exceed
 * that bound are completed and compared. */
static int next_start(const pcc_model *m, pcc_work *w, int k) {
    const pcc_real *c = w->start_cost;
    pcc_real low[4], bound, bound0, t[12];
    unsigned short near[NEAR_BLOCK];
    int i, q, n, from, to, first, best = 0;
    if (!(k <= 2 || k % 2 == 1)) {
        for (i = 0; i < PCC_N_STARTS && w->start_state[i] == 2; ++i) continue;
        best = i < PCC_N_STARTS ? i : 0;
    } else {
        target_features(m, w, t);
        low[0] = low[1] = low[2] = low[3] = c[0];
        for (i = 0; i + 4 <= PCC_N_STARTS; i += 4) { /* four chains of minima, not one */
            low[0] = c[i] < low[0] ? c[i] : low[0];
            low[1] = c[i + 1] < low[1] ? c[i + 1] : low[1];
            low[2] = c[i + 2] < low[2] ? c[i + 2] : low[2];
            low[3] = c[i + 3] < low[3] ? c[i + 3] : low[3];
        }
        for (i = PCC_N_STARTS / 4 * 4; i < PCC_N_STARTS; ++i) low[0] = c[i] < low[0] ? c[i] : low[0];
        low[0] = low[0] < low[1] ? low[0] : low[1];
        low[2] = low[2] < low[3] ? low[2] : low[3];
        low[0] = low[0] < low[2] ? low[0] : low[2];
        for (i = 0; i < PCC_N_STARTS && !(c[i] == low[0]); ++i) continue;
        if (i < PCC_N_STARTS && w->start_state[i] != 2) { /* else every row is used: row 0 */
            best = first = i;
            bound = bound0 = complete_cost(m, w, t, i);
            for (from = 0; from < PCC_N_STARTS; from = to) { /* in blocks: a short list on the stack */
                to = from + NEAR_BLOCK < PCC_N_STARTS ? from + NEAR_BLOCK : PCC_N_STARTS;
                for (i = from, n = 0; i < to; ++i) { /* the rows that could be nearer, in order, without branches */
                    near[n] = (unsigned short)i;
                    n += i != first && c[i] <= bound0;
                }
                for (q = 0; q < n; ++q) complete_cost(m, w, t, near[q]);
                for (q = 0; q < n; ++q) {
                    i = near[q];
                    if (c[i] < bound || (c[i] == bound && i < best)) {
                        best = i;
                        bound = c[i];
                    }
                }
            }
        }
    }
    w->start_state[best] = 2;
    w->start_cost[best] = (pcc_real)INFINITY;
    return best;
}

/* Trial steps an LM run may take: want, or what is left of s->max_total_iter when that is set. */
static int budget(const pcc_settings *s, int total, int want) {
    int left = s->max_total_iter - total;
    return s->max_total_iter > 0 && left < want ? left : want;
}

/* The argument checks and set-up of pcc_ik_solve: PCC_OK to go on (target in w->target, start
 * in w->u, info and u_out cleared), else the status to return. */
PCC_INTERNAL int ik_prepare(const pcc_model *m, const pcc_settings *s, pcc_work *w, const pcc_real *p_d,
                      const pcc_real *R_d, const pcc_real *u0, pcc_real *u_out, pcc_info *info) {
    if (!m || !s || !w || !p_d || !u_out || !info || s->max_iter < 1 || s->max_restarts < 0 || s->max_total_iter < 0 ||
        !(s->lambda_init > PCC_R(0.0) && s->lambda_init < LAMBDA_MAX))
        return PCC_ERR_ARGUMENT;
    info->status = PCC_ERR_INPUT;
    info->iterations = info->restarts = info->beyond_bounds = 0;
    info->position_error = info->orientation_error = info->residual = info->stationarity = PCC_R(0.0);
    zero(u_out, NU);
    if (!in_range(p_d, 3) || (R_d && !in_range(R_d, 9)) || (u0 && !in_range(u0, NU))) return PCC_ERR_INPUT;
    copy(w->target, p_d, 3);
    if (R_d) copy(w->target + 3, R_d, 9);
    if (u0) copy(w->u, u0, NU); else zero(w->u, NU);
    return PCC_OK;
}

static void ik_problems(const pcc_model *m, const pcc_settings *s, int pos_only, lm_problem *prob, lm_problem *reg) {
    prob->mode = pos_only ? MODE_POS : MODE_POSE;
    prob->bounded = 1;
    prob->scaled = 1;
    prob->abandon = 1;
    prob->ptol = s->position_tol / m->total_length;
    prob->otol = s->orientation_tol;
    prob->rtol = PCC_R(0.0);
    prob->lambda_init = s->lambda_init;
    *reg = *prob;
    reg->mode = MODE_POS_REG;
    reg->abandon = 0;
}

/* ---- the IK as a resumable job ------------------------------------------------------------ */



PCC_INTERNAL void job_done(ik_job *j, int status) {
    j->req = REQ_DONE;
    j->status = status;
}

/* Begin an LM run of p from w->u: request its first evaluation. */
static void job_run(ik_job *j, const lm_problem *p, int phase, int max_iter) {
    pcc_work *w = j->w;
    j->p = p;
    j->phase = phase;
    j->extended = 0;
    lm_start(&j->run, w, p, max_iter);
    if (p->bounded) project(j->m, w->u);
    j->first = 1;
    j->req = REQ_EVAL;
    j->x = w->u;
    j->er = j->run.r; j->eA = j->run.A; j->eg = j->run.g;
}

/* The start row of restart k >= 1, ranked for w's target (the table's costs at the first). */
PCC_INTERNAL const pcc_real *restart_start(const pcc_model *m, pcc_work *w, int pos_only, int k) {
    if (k == 1) start_costs(m, w, pos_only);
    return m->starts[next_start(m, w, k)];
}

/* Attempt k's 6-DOF run from j->w->u. */
PCC_INTERNAL void job_run_attempt(ik_job *j, int k) {
    job_run(j, &j->prob, PH_PROB, budget(j->s, j->total, j->s->max_iter));
    if (k > 0) j->run.lam *= RESTART_DAMPING; /* from a start near the target's pose */
}

/* The top of the attempt loop: the next attempt's first run, or after the last the polish. */
PCC_INTERNAL void job_attempt(ik_job *j) {
    const pcc_model *m = j->m;
    const pcc_settings *s = j->s;
    pcc_work *w = j->w;
    if (j->attempt < j->attempts && budget(s, j->total, 1) >= 1) { /* the per-solve cap: else the best so far */
        copy(w->u, j->attempt == 0 ? j->start0 : restart_start(m, w, j->pos_only, j->attempt), NU);
        if (j->pos_only) { /* first towards this attempt's start, then the position alone */
            copy(w->anchor, w->u, NU);
            job_run(j, &j->reg, PH_REG, budget(s, j->total, s->max_iter / 2));
        } else {
            job_run_attempt(j, j->attempt);
        }
        return;
    }
    j->info->restarts = j->attempt > 0 ? j->attempt - 1 : 0;
    j->polished = 0;
    if (budget(s, j->total, 1) >= 1) { /* polish the best attempt with a larger budget */
        copy(w->u, w->best, NU);
        copy(w->anchor, j->start0, NU);
        j->prob.abandon = 0;
        if (j->pos_only) job_run(j, &j->reg, PH_POLISH_REG, budget(s, j->total, s->max_iter));
        else job_run(j, &j->prob, PH_POLISH, budget(s, j->total, 4 * s->max_iter));
        return;
    }
    j->info->iterations = j->total;
    job_done(j, finish_ik(m, s, w, j->pos_only, w->best, 0, j->u_out, j->info));
}

#if !PCC_WITH_LANES
static void job_restarts_in_lanes(ik_job *j, int extend) { (void)j; (void)extend; }
#endif

/* pcc_ik_solve's 6-DOF restarts run PCC_LANES at a time (job_restarts_in_lanes), with the results
 * of taking them one by one: from the LANE_RESTARTS_FROM-th on, or from the first when the first
 * attempt took all its steps; and beside an attempt that is extended (job_extension), in case it
 * fails. When no per-solve cap is set and the attempts to run would fill two lanes or more. The
 * first restart alone is the common case (3 % of targets, most after an attempt given up early),
 * which the lanes' set-up would slow. */
#define LANE_RESTARTS_FROM 2


/* j's next attempt is j->attempt (extend = 0), or its current one is to be extended (extend = 1). */
static int restarts_in_lanes(const ik_job *j, int extend) {
    return PCC_WITH_LANES && j->speculate && !j->pos_only && j->s->max_total_iter == 0 &&
           (extend || j->attempt >= LANE_RESTARTS_FROM || j->total >= j->s->max_iter) &&
           j->attempts - j->attempt - extend >= 2 - extend;
}

/* The current run has ended (j->run.status): on to what follows it. */
PCC_INTERNAL void job_run_ended(ik_job *j) {
    const pcc_settings *s = j->s;
    pcc_work *w = j->w;
    int nr = n_rows(j->p->mode), st = j->run.status;
    pcc_real cost;
    lm_settle(&j->run, w, nr);
    j->total += j->run.it;
    if (j->alone) {
        job_done(j, st);
        return;
    }
    switch (j->phase) {
    case PH_REG:
        if (st == LM_DONE) { /* the position reached: w->r starts with its residual */
            j->info->iterations = j->total;
            j->info->restarts = j->attempt;
            job_done(j, finish_ik(j->m, s, w, j->pos_only, w->u, 1, j->u_out, j->info));
        } else {
            job_run(j, &j->prob, PH_PROB, budget(s, j->total, s->max_iter));
        }
        return;
    case PH_PROB:
        cost = dot(w->r, w->r, nr);
        if (j->best_cost < PCC_R(0.0) || cost < j->best_cost) { j->best_cost = cost; copy(w->best, w->u, NU); }
        /* the first attempt stuck this close to the target, at a stationary point: the nearest
         * reachable pose (restarts would only find it again) */
        if (st == LM_STALLED && j->attempt == 0 && PCC_R(0.5) * cost < CLOSE_COST) {
            pcc_real k;
            if (stationary(j->m, w->u, nr, w->r, w->A, w->g, &k)) st = LM_DONE;
        }
        if (st == LM_DONE) {
            j->info->iterations = j->total;
            j->info->restarts = j->attempt;
            job_done(j, finish_ik(j->m, s, w, j->pos_only, w->u, 1, j->u_out, j->info));
        } else {
            ++j->attempt;
            if (restarts_in_lanes(j, 0)) job_restarts_in_lanes(j, 0);
            else job_attempt(j);
        }
        return;
    case PH_POLISH_REG:
        job_run(j, &j->prob, PH_POLISH, budget(s, j->total, 4 * s->max_iter));
        return;
    default: /* PH_POLISH */
        cost = dot(w->r, w->r, nr);
        j->polished = st == LM_DONE || cost < j->best_cost;
        if (j->polished) copy(w->best, w->u, NU);
        j->info->iterations = j->total;
        job_done(j, finish_ik(j->m, s, w, j->pos_only, w->best, j->polished, j->u_out, j->info));
    }
}

/* An attempt at its step limit this close to a zero residual is converging slowly (along a
 * curved valley), not stuck: it goes on, accelerated, rather than restart from the table; one
 * attempt per solve. The steps the current run may go on for, else 0. */
PCC_INTERNAL int job_extension(const ik_job *j) {
    const lm_run *r = &j->run;
    int more;
    if (j->phase != PH_PROB || j->p->mode != MODE_POSE || r->status != LM_MAX_ITER || r->it != r->max_iter ||
        j->extended_once || !(r->cost < CLOSE_COST))
        return 0;
    more = budget(j->s, j->total + r->it, EXTEND_ITER * j->s->max_iter);
    return more > 0 ? more : 0;
}

PCC_INTERNAL void job_extend(ik_job *j, int more) {
    j->run.max_iter += more;
    j->extended = j->extended_once = 1;
}

/* From the current run's iterate on: its damped system to solve, or the run's end. A lone
 * attempt that could be extended stops (ATTEMPT_PARKED): whether it is depends on the attempts
 * before it. */
PCC_INTERNAL void job_step_from_iterate(ik_job *j) {
    while (!lm_goes_on(j->m, j->p, &j->run)) {
        int more = job_extension(j);
        if (more < 1) {
            job_run_ended(j);
            return;
        }
        if (j->alone) {
            job_done(j, ATTEMPT_PARKED);
            return;
        }
        if (restarts_in_lanes(j, 1)) {
            job_restarts_in_lanes(j, 1);
            return;
        }
        job_extend(j, more);
    }
    j->req = REQ_SOLVE;
    j->lam = lm_lambda(j->p, &j->run);
}

/* The requested evaluation is in (er, eA, eg); ok = 0 when it failed. */
PCC_INTERNAL void job_evaluated(ik_job *j, int ok) {
    if (!ok) { job_done(j, PCC_ERR_EVAL); return; }
    if (j->first) {
        j->first = 0;
        j->run.cost = PCC_R(0.5) * dot(j->run.r, j->run.r, n_rows(j->p->mode));
    } else if (!lm_take(j->p, &j->run)) {
        job_run_ended(j);
        return;
    }
    job_step_from_iterate(j);
}

/* A step that would leave a section's bending bound outwards from a point on it is solved again
 * with that section's radial direction held: HOLD_WEIGHT x (trace A + lambda) added to the system
 * in that direction, so that the projection onto the bounds does not bend the step into one that
 * raises the cost (an active bound, held as in an active-set method). In every mode: without it a
 * position-only solve whose solution lies within a few mrad of a bound stalls on the bound. */
static void hold_bounds(ik_job *j) {
    lm_run *r = &j->run;
    pcc_real A[NU * NU], du[NU], weight = PCC_R(0.0);
    int i, k, held = 0;
    for (i = 0; i < NS; ++i) {
        pcc_real n0, n1;
        if (!bound_normal(j->m, r->u, i, &n0, &n1)) continue;
        if (!(n0 * r->du[2 * i] + n1 * r->du[2 * i + 1] < PCC_R(0.0))) continue; /* the trial is u - du */
        if (!held) {
            copy(A, r->A, NU * NU);
            for (k = 0; k < NU; ++k) weight += A[k + k * NU];
            weight = HOLD_WEIGHT * (weight + j->lam);
            held = 1;
        }
        A[2 * i + 2 * i * NU] += weight * n0 * n0;
        A[2 * i + 1 + 2 * i * NU] += weight * n1 * n0;
        A[2 * i + (2 * i + 1) * NU] += weight * n0 * n1;
        A[2 * i + 1 + (2 * i + 1) * NU] += weight * n1 * n1;
    }
    if (held && !ldl_solve(A, j->lam, r->g, du)) copy(r->du, du, NU);
}

/* The trial point from run.du: request its evaluation. */
static void job_trial(ik_job *j) {
    hold_bounds(j);
    lm_trial(j->m, j->p, &j->run);
    j->req = REQ_EVAL;
    j->x = j->run.u_trial;
    j->er = j->run.rt; j->eA = j->run.At; j->eg = j->run.gt;
}

/* The requested system is solved into run.du; definite = 0 when it was not positive definite. */
PCC_INTERNAL void job_solved(ik_job *j, int definite) {
    if (!definite) {
        if (lm_singular(&j->run)) job_step_from_iterate(j);
        else job_run_ended(j);
        return;
    }
    if (j->extended) {
        j->req = REQ_ACCEL;
        return;
    }
    job_trial(j);
}

/* The step du with half its geodesic acceleration: (A + lam I) x = h = J^T r_vv(du) (the second
 * directional derivative is even in du), step du + x / 2 when |x| <= GEODESIC_RATIO |du| / 2;
 * else, or when h cannot be had, du alone. */
static void job_accelerate(ik_job *j) {
    lm_run *r = &j->run;
    pcc_real h[NU], x[NU];
    int i;
    if (call(j->w, F_IK_ACCEL, r->u, r->du, NULL, h, NULL) == PCC_OK && all_finite(h, NU) &&
        !ldl_solve(r->A, j->lam, h, x) &&
        PCC_R(4.0) * dot(x, x, NU) <= GEODESIC_RATIO * GEODESIC_RATIO * dot(r->du, r->du, NU))
        for (i = 0; i < NU; ++i) r->du[i] += PCC_R(0.5) * x[i];
    job_trial(j);
}

/* A job for the target and start ik_prepare put into w: its first request. */
PCC_INTERNAL void job_start(ik_job *j, const pcc_model *m, const pcc_settings *s, pcc_work *w, int pos_only,
                      pcc_real *u_out, pcc_info *info) {
    j->m = m; j->s = s; j->w = w; j->u_out = u_out; j->info = info;
    j->pos_only = pos_only;
    ik_problems(m, s, pos_only, &j->prob, &j->reg);
    copy(j->start0, w->u, NU);
    copy(w->best, w->u, NU);
    j->best_cost = PCC_R(-1.0);
    j->total = 0;
    j->extended_once = 0;
    j->alone = j->speculate = 0;
    j->attempt = 0;
    j->attempts = s->max_restarts < m->n_starts ? s->max_restarts + 1 : m->n_starts + 1;
    job_attempt(j);
}

/* Serve one request of j alone. */
PCC_INTERNAL void job_serve(ik_job *j) {
    if (j->req == REQ_EVAL) job_evaluated(j, evaluate(j->w, j->p->mode, j->x, j->er, j->eA, j->eg) == PCC_OK);
    else if (j->req == REQ_SOLVE) job_solved(j, !ldl_solve(j->run.A, j->lam, j->run.g, j->run.du));
    else if (j->req == REQ_ACCEL) job_accelerate(j);
}

int pcc_ik_solve(const pcc_model *m, const pcc_settings *s, pcc_work *w, const pcc_real *p_d,
                 const pcc_real *R_d, const pcc_real *u0, pcc_real *u_out, pcc_info *info) {
    int st = ik_prepare(m, s, w, p_d, R_d, u0, u_out, info);
    if (st != PCC_OK) return st;
    if (s->algorithm == PCC_ALG_PAPER)
        return PCC_WITH_PAPER ? ik_paper(m, s, w, R_d == NULL, u_out, info) : PCC_ERR_ARGUMENT;
    {
        ik_job j;
        job_start(&j, m, s, w, R_d == NULL, u_out, info);
        j.speculate = 1;
        while (j.req != REQ_DONE) job_serve(&j);
        return j.status;
    }
}
