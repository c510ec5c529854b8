/* libFuzzer target: arbitrary bytes as IK targets, IMU readings and settings for the C solvers.
 * Build: clang -fsanitize=fuzzer,address,undefined -DPCC_WITH_LANES=1 -I runtime/include -I generated/hku-triple \
 *        runtime/fuzz/fuzz_solvers.c runtime/src/pcckit.c generated/hku-triple/pcc_functions_double.c \
 *        generated/hku-triple/pcc_lanes_double.c -lm */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "pcckit.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    static pcc_work work;
    pcc_settings s;
    pcc_info info;
    pcc_real v[12 + 2 * PCC_N_SECTIONS + PCC_NU], u[PCC_NU];
    size_t n = size < sizeof v ? size : sizeof v;
    int mode = size ? data[0] : 0, i;
    memset(v, 0, sizeof v);
    if (size > 1) memcpy(v, data + 1, n > size - 1 ? size - 1 : n);
    pcc_default_settings(&s);
    s.max_iter = 1 + (mode & 15);
    s.max_restarts = (mode >> 4) & 3;
    s.paper_max_iter = 20;
    s.algorithm = (mode >> 6) & 1;
    pcc_ik_solve(pcc_default_model(), &s, &work, v, (mode & 128) ? NULL : v + 3, (mode & 32) ? v + 12 + 2 * PCC_N_SECTIONS : NULL, u, &info);
    for (i = 0; i < PCC_NU; ++i)
        if (u[i] != u[i]) __builtin_trap(); /* never NaN in the outputs */
    pcc_fk_solve(pcc_default_model(), &s, &work, v + 12, u, &info);
    for (i = 0; i < PCC_NU; ++i)
        if (u[i] != u[i]) __builtin_trap();
    return 0;
}
