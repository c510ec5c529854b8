/* Firmware example: the 1 kHz pose-tracking loop on an STM32F427 (see ../README.md).
 * Built with CONTROL=1 the velocity-level QP controller (pcc_control.h, exact active set) computes
 * the motor commands; otherwise the loop's tendon-length P controller does. */
#include "board.h"
#include "control_loop.h"
#if PCC_WITH_CONTROL
#include "pcc_control.h"
#endif

#define MAX_STALE_TICKS 10

static pcc_loop loop;
static pcc_tendon_p_controller controller = {PCC_R(20.0), PCC_R(0.02)};
#if PCC_WITH_CONTROL
static pcc_qp_settings qp_settings;
static pcc_qp_state qp_state;
#endif

int main(void) {
    pcc_real roll_pitch[2 * PCC_N_SECTIONS], p[3], R[9];
    int stale = 0, i;
#if PCC_WITH_CONTROL
    pcc_real p_d[3] = {PCC_R(0.0), PCC_R(0.0), PCC_R(0.0)}, dp_d[3], u_prev[PCC_NU], du_d[PCC_NU];
    pcc_real encoders[PCC_N_TENDONS];
    pcc_qp_default_settings(&qp_settings);
    pcc_qp_reset(&qp_state);
#endif
    board_init();
    pcc_loop_init(&loop, pcc_tendon_p_control, &controller);
#if PCC_WITH_CONTROL
    pcc_tip_pose(&loop.work, loop.u_desired, p_d, R);
    for (i = 0; i < PCC_NU; ++i) u_prev[i] = loop.u_desired[i];
#endif
    for (;;) {
        int new_target;
        board_wait_tick();
        new_target = board_read_target(p, R);
        if (board_read_attitudes(roll_pitch) == 0) {
            pcc_loop_step(&loop, roll_pitch, new_target ? p : 0, R);
            stale = 0;
#if PCC_WITH_CONTROL
            for (i = 0; i < 3; ++i) {
                pcc_real target = new_target ? p[i] : p_d[i];
                dp_d[i] = (target - p_d[i]) / PCC_CONTROL_DT;
                p_d[i] = target;
            }
            for (i = 0; i < PCC_NU; ++i) {
                du_d[i] = (loop.u_desired[i] - u_prev[i]) / PCC_CONTROL_DT;
                u_prev[i] = loop.u_desired[i];
            }
            board_read_encoders(encoders);
            pcc_qp_step(&qp_settings, &qp_state, &loop.work, p_d, dp_d, loop.u_desired, du_d, loop.u_current,
                        encoders, loop.motor_velocity);
#endif
        } else if (++stale > MAX_STALE_TICKS) { /* no attitudes: stop rather than act on old data */
            for (i = 0; i < PCC_N_TENDONS; ++i) loop.motor_velocity[i] = PCC_R(0.0);
        }
        board_write_motors(loop.motor_velocity);
    }
}
