/* Minimal use of the pcckit C runtime: IK to a pose, then FK from the IMU readings it implies. */
#include <stdio.h>

#include "pcckit.h"

int main(void) {
    static pcc_work work; /* caller-owned, fixed size, no heap */
    const pcc_model *model = pcc_default_model();
    pcc_settings settings;
    pcc_info info;
    pcc_real p_d[3] = {PCC_R(0.1), PCC_R(0.05), PCC_R(0.3)};
    pcc_real u[PCC_NU], ab[PCC_NU], lengths[PCC_N_TENDONS];
    pcc_real imu[2 * PCC_N_SECTIONS] = {0};
    int i, status;

    pcc_default_settings(&settings);
    status = pcc_ik_solve(model, &settings, &work, p_d, NULL, NULL, u, &info);
    printf("model %s: IK status %d after %d iterations, position error %.3g m\n", pcc_model_name(), status,
           info.iterations, (double)info.position_error);
    pcc_to_alpha_beta(u, ab);
    for (i = 0; i < PCC_N_SECTIONS; ++i)
        printf("  section %d: alpha %.6f beta %.6f\n", i + 1, (double)ab[2 * i], (double)ab[2 * i + 1]);
    if (pcc_tendon_lengths(&work, u, lengths) == PCC_OK) {
        printf("  tendon lengths:");
        for (i = 0; i < PCC_N_TENDONS; ++i) printf(" %.5f", (double)lengths[i]);
        printf("\n");
    }
    { /* the roll and pitch the IMUs read at u (the model's gravity: a hanging robot reads a roll near pi) */
        static pcc_real dq[4 * PCC_N_SECTIONS * PCC_N_SECTIONS];
        const pcc_real *in[1];
        pcc_real *out[2];
        in[0] = u;
        out[0] = imu;
        out[1] = dq;
        if (pcc_function_eval(&work, PCC_FN_IMU_ATTITUDE, in, out) != PCC_OK) return 1;
    }
    status = pcc_fk_solve(model, &settings, &work, imu, u, &info);
    printf("FK status %d, residual %.3g\n", status, (double)info.residual);
    return status < 0;
}
