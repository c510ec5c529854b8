/* Test driver for tests/test_sections.py: runs the C solvers, maps and controllers of one
 * generated model on commands from stdin, one result line each (built with ASan/UBSan there).
 *   fk <2N>                 -> status beyond_bounds u[NU] residual
 *   fkk K <2N K>            -> status beyond_bounds u[NU] residual
 *   ik <p 3> <R 9>          -> status iterations u[NU] position_error orientation_error
 *   ikp <p 3>               -> status iterations u[NU] position_error
 *   len <u NU>              -> status lengths[M]
 *   tip <u NU>              -> status p[3] R[9]
 *   pid <u_d NU> <u_c NU> <att 2N> <rate 2N> <motor M>   -> status cmd[M] (state kept)
 *   qp <p_d 3> <dp_d 3> <u_d NU> <du_d NU> <u_c NU> <L M> -> status cmd[M] (state kept)
 *   reset                   -> ok (controller states) */
#include <stdio.h>
#include <string.h>

#include "pcc_control.h"
#include "pcckit.h"

#define NU PCC_NU
#define NQ (2 * PCC_N_SECTIONS)
#define NM PCC_N_TENDONS
#define MAX_READINGS 8

static int read_reals(pcc_real *x, int n) {
    int i;
    double v;
    for (i = 0; i < n; ++i) {
        if (scanf("%lf", &v) != 1) return 0;
        x[i] = (pcc_real)v;
    }
    return 1;
}

static void print_reals(const pcc_real *x, int n) {
    int i;
    for (i = 0; i < n; ++i) printf(" %.17g", (double)x[i]);
}

int main(void) {
    static pcc_work work;
    static pcc_real buf[4 * NU + 2 * NQ + 2 * NM + 2 * NQ * MAX_READINGS + 32];
    const pcc_model *m = pcc_default_model();
    pcc_settings s;
    pcc_info info;
    pcc_pid_gains gains;
    pcc_pid_state pid;
    pcc_qp_settings qs;
    pcc_qp_state qst;
    pcc_real u[NU], out[NM + 12];
    char op[16];
    int st, k;
    pcc_default_settings(&s);
    pcc_pid_default_gains(&gains);
    pcc_pid_reset(&pid);
    pcc_qp_default_settings(&qs);
    pcc_qp_reset(&qst);
    while (scanf("%15s", op) == 1) {
        if (!strcmp(op, "fk") || !strcmp(op, "fkk")) {
            k = 1;
            if (op[2] == 'k' && (scanf("%d", &k) != 1 || k < 1 || k > MAX_READINGS)) return 2;
            if (!read_reals(buf, NQ * k)) return 2;
            st = pcc_fk_solve_readings(m, &s, &work, k, buf, u, &info);
            printf("%d %d", st, info.beyond_bounds);
            print_reals(u, NU);
            print_reals(&info.residual, 1);
        } else if (!strcmp(op, "ik") || !strcmp(op, "ikp")) {
            int pose = op[2] != 'p';
            if (!read_reals(buf, pose ? 12 : 3)) return 2;
            st = pcc_ik_solve(m, &s, &work, buf, pose ? buf + 3 : NULL, NULL, u, &info);
            printf("%d %d", st, info.iterations);
            print_reals(u, NU);
            print_reals(&info.position_error, 1);
            if (pose) print_reals(&info.orientation_error, 1);
        } else if (!strcmp(op, "len")) {
            if (!read_reals(buf, NU)) return 2;
            st = pcc_tendon_lengths(&work, buf, out);
            printf("%d", st);
            print_reals(out, NM);
        } else if (!strcmp(op, "tip")) {
            if (!read_reals(buf, NU)) return 2;
            st = pcc_tip_pose(&work, buf, out, out + 3);
            printf("%d", st);
            print_reals(out, 12);
        } else if (!strcmp(op, "pid")) {
            if (!read_reals(buf, 2 * NU + 2 * NQ + NM)) return 2;
            st = pcc_pid_step(&gains, &pid, &work, buf, buf + NU, buf + 2 * NU, buf + 2 * NU + NQ,
                              buf + 2 * NU + 2 * NQ, out);
            printf("%d", st);
            print_reals(out, NM);
        } else if (!strcmp(op, "qp")) {
            if (!read_reals(buf, 6 + 3 * NU + NM)) return 2;
            st = pcc_qp_step(&qs, &qst, &work, buf, buf + 3, buf + 6, buf + 6 + NU, buf + 6 + 2 * NU,
                             buf + 6 + 3 * NU, out);
            printf("%d", st);
            print_reals(out, NM);
        } else if (!strcmp(op, "reset")) {
            pcc_pid_reset(&pid);
            pcc_qp_reset(&qst);
            printf("ok");
        } else {
            return 2;
        }
        printf("\n");
    }
    return 0;
}
