/* Board-independent 1 kHz pose-tracking loop (see control_loop.h). */
#include "control_loop.h"

static void zero(pcc_real *x, int n) {
    int i;
    for (i = 0; i < n; ++i) x[i] = PCC_R(0.0);
}

void pcc_tendon_p_control(void *ctx, const pcc_real *u_desired, const pcc_real *u_current,
                          const pcc_real *l_desired, const pcc_real *l_current, pcc_real *motor_velocity) {
    const pcc_tendon_p_controller *c = (const pcc_tendon_p_controller *)ctx;
    int i;
    (void)u_desired;
    (void)u_current;
    for (i = 0; i < PCC_N_TENDONS; ++i) {
        pcc_real v = c->gain * (l_desired[i] - l_current[i]);
        if (v > c->max_velocity) v = c->max_velocity;
        if (v < -c->max_velocity) v = -c->max_velocity;
        motor_velocity[i] = v;
    }
}

void pcc_loop_init(pcc_loop *loop, pcc_controller_fn controller, void *controller_ctx) {
    loop->model = pcc_default_model();
    pcc_default_settings(&loop->settings);
    /* tracking targets: 10 um and 0.1 mrad, far below the robot's mechanical accuracy and above
     * float32 rounding of the tip pose, so warm-started IK needs a few iterations per tick */
    loop->settings.position_tol = PCC_R(1e-5);
    loop->settings.orientation_tol = PCC_R(1e-4);
    loop->settings.lambda_init = PCC_R(1e-3); /* warm starts: near Gauss-Newton steps (lambda = mu |r|) */
    loop->settings.max_total_iter = PCC_LOOP_IK_MAX_ITER; /* no target can overrun a tick */
    loop->controller = controller;
    loop->controller_ctx = controller_ctx;
    zero(loop->u_current, PCC_NU);
    zero(loop->u_desired, PCC_NU);
    pcc_tendon_lengths(&loop->work, loop->u_desired, loop->l_desired);
    pcc_tendon_lengths(&loop->work, loop->u_current, loop->l_current);
    zero(loop->motor_velocity, PCC_N_TENDONS);
    loop->have_target = 0;
    loop->steps = loop->fk_failures = loop->ik_failures = 0;
#if PCC_LOOP_FILTER
    loop->use_filter = 0;
    loop->filter_failures = 0;
#endif
}

#if PCC_LOOP_FILTER
int pcc_loop_use_filter(pcc_loop *loop) {
    int st;
    pcc_fkf_default_settings(&loop->filter_settings);
    st = pcc_fkf_init(&loop->filter_settings, &loop->filter, loop->u_current);
    loop->use_filter = st == PCC_OK;
    return st;
}
#endif

int pcc_loop_set_target(pcc_loop *loop, const pcc_real *p, const pcc_real *R) {
    pcc_real u[PCC_NU];
    /* warm start: the last desired configuration (targets move little between ticks) */
    const pcc_real *start = loop->have_target ? loop->u_desired : loop->u_current;
    int st = pcc_ik_solve(loop->model, &loop->settings, &loop->work, p, R, start, u, &loop->ik);
    if (st < 0) {
        ++loop->ik_failures;
        return st;
    }
    if (st != PCC_OK) ++loop->ik_failures;
    {
        int i;
        for (i = 0; i < PCC_NU; ++i) loop->u_desired[i] = u[i];
    }
    pcc_tendon_lengths(&loop->work, loop->u_desired, loop->l_desired);
    loop->have_target = 1;
    return st;
}

int pcc_loop_step(pcc_loop *loop, const pcc_real *roll_pitch, const pcc_real *p_target, const pcc_real *R_target) {
    pcc_real u[PCC_NU];
    int st = pcc_fk_solve(loop->model, &loop->settings, &loop->work, roll_pitch, u, &loop->fk);
    int i;
    ++loop->steps;
#if PCC_LOOP_FILTER
    if (loop->use_filter) { /* the filter's tick: FK's solution, or a prediction when FK failed */
        if (pcc_fkf_step(&loop->filter_settings, &loop->filter, &loop->work, st < 0 ? 0 : u, PCC_R(0.0)) < 0)
            ++loop->filter_failures; /* its state kept; u_current then is FK's */
        else if (st >= 0)
            for (i = 0; i < PCC_NU; ++i) u[i] = loop->filter.x[i];
    }
#endif
    if (st < 0) {
        ++loop->fk_failures;
        zero(loop->motor_velocity, PCC_N_TENDONS);
        return st;
    }
    for (i = 0; i < PCC_NU; ++i) loop->u_current[i] = u[i];
    pcc_tendon_lengths(&loop->work, loop->u_current, loop->l_current);
    if (p_target) pcc_loop_set_target(loop, p_target, R_target);
    if (loop->have_target && loop->controller)
        loop->controller(loop->controller_ctx, loop->u_desired, loop->u_current, loop->l_desired, loop->l_current,
                         loop->motor_velocity);
    else
        zero(loop->motor_velocity, PCC_N_TENDONS);
    return st;
}
