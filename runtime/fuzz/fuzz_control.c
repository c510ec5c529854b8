/* libFuzzer target: arbitrary bytes as the controllers' inputs (the paper's cascade, and the QP
 * solved exactly and by OSQP, both keeping their warm start across inputs). Commands must never be
 * NaN, and the QP's must stay within the motor velocity limit.
 * Build (see tests/test_cbuild.py): clang -fsanitize=fuzzer,address,undefined with
 * runtime/src/{pcckit.c,pcc_control.c}, the generated functions and the OSQP sources. */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "pcc_control.h"

#define NQ (2 * PCC_N_SECTIONS)

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    static pcc_work work;
    static pcc_qp_state qst, ost;
    static int started;
    pcc_pid_gains g;
    pcc_pid_state pst;
    pcc_qp_settings qs;
    pcc_real v[3 * PCC_NU + 2 * NQ + 2 * PCC_N_TENDONS + 6], cmd[PCC_N_TENDONS];
    const pcc_real *ud = v, *uc = v + PCC_NU, *dud = v + 2 * PCC_NU, *att = v + 3 * PCC_NU, *rate = att + NQ;
    const pcc_real *mv = rate + NQ, *enc = mv + PCC_N_TENDONS, *p = enc + PCC_N_TENDONS, *dp = p + 3;
    size_t n = size < sizeof v ? size : sizeof v;
    int i, k;
    if (!started) {
        pcc_qp_reset(&qst);
        pcc_osqp_reset(&ost);
        started = 1;
    }
    memset(v, 0, sizeof v);
    memcpy(v, data, n);
    pcc_pid_default_gains(&g);
    pcc_pid_reset(&pst);
    pcc_pid_step(&g, &pst, &work, ud, uc, att, rate, mv, cmd);
    for (i = 0; i < PCC_N_TENDONS; ++i)
        if (cmd[i] != cmd[i]) __builtin_trap();
    pcc_qp_default_settings(&qs);
    for (k = 0; k < 2; ++k) {
        if (k == 0) pcc_qp_step(&qs, &qst, &work, p, dp, ud, dud, uc, enc, cmd);
        else pcc_osqp_step(&qs, &ost, &work, p, dp, ud, dud, uc, enc, cmd);
        for (i = 0; i < PCC_N_TENDONS; ++i)
            if (cmd[i] != cmd[i] || cmd[i] > qs.params[PCC_QP_PARAM_V_MAX] * PCC_R(1.000001) ||
                cmd[i] < -qs.params[PCC_QP_PARAM_V_MAX] * PCC_R(1.000001))
                __builtin_trap();
    }
    return 0;
}
