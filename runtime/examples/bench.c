/* Times the C solvers on targets from a file: per-solve wall time around each call.
 * Input (stdin, text): count, then count lines of p(3) R(9, column-major) imu(2N).
 * Output: one line per target: ik_status ik_iter ik_ns pos_err ori_err fk_status fk_ns fk_tilt_err */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>

#include "pcckit.h"

static double now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

int main(int argc, char **argv) {
    static pcc_work work;
    const pcc_model *model = pcc_default_model();
    pcc_settings s;
    pcc_info ik, fk;
    int count, k, i, repeat = argc > 1 && argv[1][0] == 'r' ? 5 : 1;
    pcc_default_settings(&s);
    if (scanf("%d", &count) != 1) return 2;
    for (k = 0; k < count; ++k) {
        double v[12 + 2 * PCC_N_SECTIONS], best_ik = 1e300, best_fk = 1e300, t;
        pcc_real p[3], R[9], imu[2 * PCC_N_SECTIONS], u[PCC_NU];
        int r;
        for (i = 0; i < 12 + 2 * PCC_N_SECTIONS; ++i)
            if (scanf("%lf", &v[i]) != 1) return 2;
        for (i = 0; i < 3; ++i) p[i] = (pcc_real)v[i];
        for (i = 0; i < 9; ++i) R[i] = (pcc_real)v[3 + i];
        for (i = 0; i < 2 * PCC_N_SECTIONS; ++i) imu[i] = (pcc_real)v[12 + i];
        for (r = 0; r < repeat; ++r) { /* best of a few repeats: the machine is shared */
            t = now_ns();
            pcc_ik_solve(model, &s, &work, p, R, NULL, u, &ik);
            t = now_ns() - t;
            if (t < best_ik) best_ik = t;
            t = now_ns();
            pcc_fk_solve(model, &s, &work, imu, u, &fk);
            t = now_ns() - t;
            if (t < best_fk) best_fk = t;
        }
        printf("%d %d %.0f %.3e %.3e %d %.0f %.3e %d\n", ik.status, ik.iterations, best_ik, (double)ik.position_error,
               (double)ik.orientation_error, fk.status, best_fk, (double)fk.orientation_error, ik.restarts);
    }
    return 0;
}
