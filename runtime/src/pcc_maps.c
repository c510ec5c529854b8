/* pcckit C runtime, maps: tip pose, tendon lengths, pose errors and quaternions, one or many. */
#include "pcc_internal.h"

int pcc_tip_pose(pcc_work *w, const pcc_real *u, pcc_real *p, pcc_real *R) {
    if (!w || !u || !p || !R) return PCC_ERR_ARGUMENT;
    if (!all_finite(u, NU)) { zero(p, 3); zero(R, 9); return PCC_ERR_INPUT; }
    return call(w, F_TIP, u, NULL, NULL, p, R);
}

int pcc_tendon_lengths(pcc_work *w, const pcc_real *u, pcc_real *lengths) {
    if (!w || !u || !lengths) return PCC_ERR_ARGUMENT;
    if (!all_finite(u, NU)) { zero(lengths, PCC_N_TENDONS); return PCC_ERR_INPUT; }
    return call(w, F_TENDON, u, NULL, NULL, lengths, NULL);
}

void pcc_pose_errors_batch(int count, const pcc_real *p, const pcc_real *R, const pcc_real *p_d, const pcc_real *R_d,
                           pcc_real *perr, pcc_real *oerr) {
    int k, i;
    if (count < 0 || !p || !p_d || !perr || (R_d && (!R || !oerr))) return;
    for (k = 0; k < count; ++k) {
        pcc_real sp = PCC_R(0.0), sr = PCC_R(0.0), d;
        for (i = 0; i < 3; ++i) {
            d = p[3 * k + i] - p_d[3 * k + i];
            sp += d * d;
        }
        perr[k] = P_SQRT(sp);
        if (!R_d) continue;
        for (i = 0; i < 9; ++i) {
            d = R[9 * k + i] - R_d[9 * k + i];
            sr += d * d;
        }
        oerr[k] = chord_angle(P_SQRT(sr) / (PCC_R(2.0) * P_SQRT(PCC_R(2.0))));
    }
}

void pcc_quaternions_to_rotations(int count, const pcc_real *q, pcc_real *R) {
    int k;
    if (count < 0 || !q || !R) return;
    for (k = 0; k < count; ++k, q += 4, R += 9) {
        pcc_real n = P_SQRT(((q[0] * q[0] + q[1] * q[1]) + q[2] * q[2]) + q[3] * q[3]);
        pcc_real w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
        R[0] = PCC_R(1.0) - PCC_R(2.0) * (y * y + z * z);
        R[1] = PCC_R(2.0) * (x * y + w * z);
        R[2] = PCC_R(2.0) * (x * z - w * y);
        R[3] = PCC_R(2.0) * (x * y - w * z);
        R[4] = PCC_R(1.0) - PCC_R(2.0) * (x * x + z * z);
        R[5] = PCC_R(2.0) * (y * z + w * x);
        R[6] = PCC_R(2.0) * (x * z + w * y);
        R[7] = PCC_R(2.0) * (y * z - w * x);
        R[8] = PCC_R(1.0) - PCC_R(2.0) * (x * x + y * y);
    }
}

int pcc_maps_batch(pcc_work *w, int count, const pcc_real *u, pcc_real *p, pcc_real *R, pcc_real *lengths) {
    int k, worst = PCC_OK;
    if (!w || count < 0 || !u || !p || !R || !lengths) return PCC_ERR_ARGUMENT;
    for (k = 0; k < count; ++k) {
        int st = pcc_tip_pose(w, u + NU * k, p + 3 * k, R + 9 * k);
        if (!st) st = pcc_tendon_lengths(w, u + NU * k, lengths + PCC_N_TENDONS * k);
        if (st < worst) worst = st;
    }
    return worst;
}
