/* Firmware example: the 1 kHz pose-tracking loop on an STM32F427 (see ../README.md). */
#include "board.h"
#include "control_loop.h"

#define MAX_STALE_TICKS 10

static pcc_loop loop;
static pcc_tendon_p_controller controller = {PCC_R(20.0), PCC_R(0.02)};

int main(void) {
    pcc_real roll_pitch[2 * PCC_N_SECTIONS], p[3], R[9];
    int stale = 0;
    board_init();
    pcc_loop_init(&loop, pcc_tendon_p_control, &controller);
    for (;;) {
        int new_target;
        board_wait_tick();
        new_target = board_read_target(p, R);
        if (board_read_attitudes(roll_pitch) == 0) {
            pcc_loop_step(&loop, roll_pitch, new_target ? p : 0, R);
            stale = 0;
        } else if (++stale > MAX_STALE_TICKS) { /* no attitudes: stop rather than act on old data */
            int i;
            for (i = 0; i < PCC_N_TENDONS; ++i) loop.motor_velocity[i] = PCC_R(0.0);
        }
        board_write_motors(loop.motor_velocity);
    }
}
