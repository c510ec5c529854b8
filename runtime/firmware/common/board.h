/*
 * Board interface of the pcckit firmware example. A port implements these few functions with
 * its HAL (see stm32f427/board.c for the skeleton and mps2-an386/board.c for the emulator).
 */
#ifndef PCC_BOARD_H
#define PCC_BOARD_H

#include "pcckit.h"

/* Clocks, the 1 kHz control tick, IMU and motor drivers. */
void board_init(void);

/* Block until the next control tick (1 ms). */
void board_wait_tick(void);

/* Roll and pitch of every end disk, roll_pitch[2N] = (roll_1, pitch_1, ...) in rad, as the
 * IMUs' attitude filters report them (yaw is not used). Returns 0 when fresh readings arrived. */
int board_read_attitudes(pcc_real *roll_pitch);

/* A new tip target from the host link: position p[3] (m) and rotation R[9] (column-major).
 * Returns 1 when a new target arrived, 0 otherwise. */
int board_read_target(pcc_real *p, pcc_real *R);

/* Tendon lengths the motors have paid out, from their encoders (m), one per tendon (used by the
 * QP controller's pretension regulation), homed: with the robot straight and every tendon at the
 * pretension, each reads the model's tendon length less pretension / tendon_stiffness + slack. */
void board_read_encoders(pcc_real *lengths);

/* Tendon motor commands, one velocity per tendon (m/s of tendon length, + = lengthen). */
void board_write_motors(const pcc_real *velocity);

#endif /* PCC_BOARD_H */
