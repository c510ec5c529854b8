/*
 * Test-vector runner on QEMU's mps2-an386 (Cortex-M4F): FK and IK on the vectors of
 * pcc_test_vectors.h (written by scripts/firmware-test), then the 1 kHz loop along a trajectory.
 * Results go to the host through semihosting, one line per solve, floats as exact bit patterns.
 * Timing: SysTick on the CPU clock; under `qemu -icount shift=0` one instruction is 1 ns of
 * virtual time, so ticks convert to instructions with the calibration line (CAL).
 */
#include <stdint.h>

#include "control_loop.h"
#include "pcc_test_vectors.h"
#if PCC_WITH_CONTROL
#include "pcc_control.h"
#endif
#include "semihost.h"
#include "startup.h"

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define FK_REPEATS 16
#define CAL_LOOPS 100000

static pcc_loop loop;
static pcc_tendon_p_controller controller = {PCC_R(20.0), PCC_R(0.02)};

static uint32_t now(void) { return SYST_CVR; }
static uint32_t elapsed(uint32_t start, uint32_t end) { return (start - end) & 0xFFFFFFu; } /* down-counter */

static void calibrate(void) {
    uint32_t t0, t1, t2, n = CAL_LOOPS;
    t0 = now();
    t1 = now();
    __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc"); /* 2 instructions per loop */
    t2 = now();
    line_str("CAL ");
    line_int(2L * CAL_LOOPS);
    line_str(" ");
    line_int((long)elapsed(t1, t2));
    line_str(" ");
    line_int((long)elapsed(t0, t1));
    line_end();
}

/* one result line: "TAG k i_1 .. i_n x_1 .. x_m", the reals as exact bit patterns */
static void report(const char *tag, int k, const long *ints, int n_ints, const pcc_real *x, int n_x) {
    int i;
    line_str(tag);
    line_str(" ");
    line_int(k);
    for (i = 0; i < n_ints; ++i) {
        line_str(" ");
        line_int(ints[i]);
    }
    for (i = 0; i < n_x; ++i) {
        line_str(" ");
        line_real(x[i]);
    }
    line_end();
}

#if PCC_WITH_CONTROL && defined(PCC_QP_TEST_N)
/* The whole 1 kHz step with the QP controller over the recorded sequence: FK from the recorded IMU
 * readings (then the FK filter, when filtered), warm IK to the recorded target, the QP on the
 * loop's configurations and the recorded encoder lengths. One line a step: "TAG k ik_status ticks
 * ik_iterations qp_status qp_iterations u_current". Returns whether a step failed. */
static int whole_qp_steps(const pcc_qp_settings *qs, pcc_qp_state *qst, const char *tag, int filtered) {
    pcc_real u_prev[PCC_NU], du_d[PCC_NU];
    uint32_t t0, dt;
    int i, k, st, failed = 0;
    pcc_qp_reset(qst);
    pcc_loop_init(&loop, 0, 0);
#if PCC_LOOP_FILTER
    if (filtered) failed |= pcc_loop_use_filter(&loop) != PCC_OK;
#else
    failed |= filtered;
#endif
    for (k = 0; k < PCC_QP_TEST_N; ++k) {
        t0 = now();
        st = pcc_loop_step(&loop, QP_IMU[k], QP_P[k], 0);
        for (i = 0; i < PCC_NU; ++i) {
            du_d[i] = k ? (loop.u_desired[i] - u_prev[i]) / PCC_CONTROL_DT : PCC_R(0.0);
            u_prev[i] = loop.u_desired[i];
        }
        st |= pcc_qp_step(qs, qst, &loop.work, QP_P[k], QP_DP[k], loop.u_desired, du_d, loop.u_current, QP_LC[k],
                          loop.motor_velocity);
        dt = elapsed(t0, now());
        failed |= st < 0;
#if PCC_LOOP_FILTER
        failed |= loop.filter_failures > 0;
#endif
        {
            long v[5] = {loop.ik.status, (long)dt, loop.ik.iterations, qst->status, qst->iterations};
            report(tag, k, v, 5, loop.u_current, PCC_NU);
        }
    }
    return failed;
}
#endif

int main(void) {
    static pcc_work work;
    const pcc_model *model = pcc_default_model();
    pcc_settings s;
    pcc_info info;
    pcc_real u[PCC_NU];
    uint32_t t0, dt;
    int k, r, st, failed = 0;

    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0;
    SYST_CSR = 5u; /* processor clock, no interrupt, enable */
    pcc_default_settings(&s);
    calibrate();

    for (k = 0; k < PCC_TEST_N; ++k) {
        t0 = now();
        for (r = 0; r < FK_REPEATS; ++r) st = pcc_fk_solve(model, &s, &work, TEST_IMU[k], u, &info);
        dt = elapsed(t0, now());
        failed |= st < 0;
        {
            long v[4] = {st, info.iterations, (long)dt, FK_REPEATS};
            report("FK", k, v, 4, u, PCC_NU);
        }
    }
    for (k = 0; k < PCC_TEST_N; ++k) {
        const pcc_real *R = TEST_POSITION_ONLY[k] ? 0 : TEST_R[k];
        t0 = now();
        st = pcc_ik_solve(model, &s, &work, TEST_P[k], R, 0, u, &info);
        dt = elapsed(t0, now());
        failed |= st < 0;
        {
            long v[4] = {st, info.iterations, (long)dt, 1};
            report("IK", k, v, 4, u, PCC_NU);
        }
    }

    /* the 1 kHz loop along the trajectory: fresh attitudes (FK) and a new tip target (IK
     * warm-started from the last desired configuration) every step, then the controller */
    pcc_loop_init(&loop, pcc_tendon_p_control, &controller);
    for (k = 0; k < PCC_TRAJ_N; ++k) {
        pcc_info ik_info;
        t0 = now();
        st = pcc_loop_step(&loop, TRAJ_IMU[k], TRAJ_P[k], TRAJ_R[k]);
        dt = elapsed(t0, now());
        ik_info = loop.ik;
        failed |= st < 0 || ik_info.status < 0;
        {
            long v[3] = {ik_info.status, (long)dt, ik_info.iterations};
            report("STEP", k, v, 3, loop.u_desired, PCC_NU);
        }
    }
#if PCC_WITH_CONTROL && defined(PCC_QP_TEST_N)
    { /* the QP controller (exact active set, float32) on a recorded input sequence, and OSQP on it */
        static const struct {
            const char *tag;
            int (*step)(const pcc_qp_settings *, pcc_qp_state *, pcc_work *, const pcc_real *, const pcc_real *,
                        const pcc_real *, const pcc_real *, const pcc_real *, const pcc_real *, pcc_real *);
            void (*reset)(pcc_qp_state *);
        } solvers[] = {
            {"QP", pcc_qp_step, pcc_qp_reset},
#if PCC_WITH_OSQP
            {"OSQP", pcc_osqp_step, pcc_osqp_reset},
#endif
        };
        pcc_qp_settings qs;
        pcc_qp_state qst;
        pcc_real cmd[PCC_N_TENDONS];
        unsigned n;
        pcc_qp_default_settings(&qs);
        for (n = 0; n < sizeof solvers / sizeof solvers[0]; ++n) {
            solvers[n].reset(&qst);
            for (k = 0; k < PCC_QP_TEST_N; ++k) {
                t0 = now();
                st = solvers[n].step(&qs, &qst, &work, QP_P[k], QP_DP[k], QP_UD[k], QP_DUD[k], QP_UC[k], QP_LC[k],
                                     cmd);
                dt = elapsed(t0, now());
                failed |= st < 0;
                {
                    long v[3] = {qst.status, qst.iterations, (long)dt};
                    report(solvers[n].tag, k, v, 3, cmd, PCC_N_TENDONS);
                }
            }
        }
        /* the whole 1 kHz step with the QP controller, as runtime/firmware/stm32f427/main.c runs it;
         * then with the FK filter in the loop (its estimate the QP's u_current) */
        failed |= whole_qp_steps(&qs, &qst, "QPSTEP", 0);
#if PCC_LOOP_FILTER
        failed |= whole_qp_steps(&qs, &qst, "QPFSTEP", 1);
#endif
    }
#endif
#if PCC_LOOP_FILTER && defined(PCC_FKF_TEST_N)
    { /* the FK filter alone on a recorded sequence of FK solutions */
        static pcc_fkf_state fst;
        pcc_fkf_settings fs;
        pcc_real diag[2 * PCC_NU];
        int i;
        pcc_fkf_default_settings(&fs);
        failed |= pcc_fkf_init(&fs, &fst, 0) != PCC_OK;
        for (k = 0; k < PCC_FKF_TEST_N; ++k) {
            t0 = now();
            st = pcc_fkf_step(&fs, &fst, &work, FKF_U[k], PCC_R(0.0));
            dt = elapsed(t0, now());
            failed |= st != PCC_OK;
            for (i = 0; i < 2 * PCC_NU; ++i) diag[i] = fst.P[i + 2 * PCC_NU * i];
            {
                long v[2] = {st, (long)dt};
                report("FKF", k, v, 2, fst.x, 2 * PCC_NU);
                report("FKFP", k, v, 0, diag, 2 * PCC_NU);
            }
        }
    }
#endif
    line_str("STACK ");
    line_int((long)startup_stack_high_water());
    line_end();
    line_str(failed ? "FAILED" : "DONE");
    line_end();
    sh_exit(failed);
    return 0;
}
