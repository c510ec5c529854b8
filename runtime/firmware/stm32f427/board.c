/*
 * STM32F427 board skeleton: the 1 kHz tick from SysTick at 180 MHz; IMU, target link and motor
 * drivers are left as marked stubs for the port's HAL (UART/SPI IMU drivers, motor PWM or CAN).
 * Clock tree set-up (PLL to 180 MHz) belongs in board_init, e.g. the HAL's SystemClock_Config.
 */
#include <stdint.h>

#include "board.h"

#define HCLK_HZ 180000000u
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

static volatile uint32_t ticks;

void SysTick_Handler(void) { ++ticks; }

void board_init(void) {
    /* port: clocks (PLL -> 180 MHz), IMU buses, motor timers */
    SYST_RVR = HCLK_HZ / 1000u - 1u;
    SYST_CVR = 0;
    SYST_CSR = 7u; /* processor clock, interrupt, enable */
}

void board_wait_tick(void) {
    uint32_t t = ticks;
    while (ticks == t) __asm__ volatile("wfi");
}

int board_read_attitudes(pcc_real *roll_pitch) {
    /* port: latest roll and pitch of every end-disk IMU (its attitude filter output), rad */
    int i;
    for (i = 0; i < 2 * PCC_N_SECTIONS; ++i) roll_pitch[i] = PCC_R(0.0);
    return 1; /* no fresh reading */
}

int board_read_target(pcc_real *p, pcc_real *R) {
    /* port: poll the host link for a new tip target */
    (void)p;
    (void)R;
    return 0;
}

void board_read_encoders(pcc_real *lengths) {
    /* port: encoder counts -> paid-out tendon length per motor */
    int i;
    for (i = 0; i < PCC_N_TENDONS; ++i) lengths[i] = PCC_R(0.0);
}

void board_write_motors(const pcc_real *velocity) {
    /* port: one velocity command per tendon motor */
    (void)velocity;
}
