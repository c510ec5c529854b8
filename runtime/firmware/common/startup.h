#ifndef PCC_STARTUP_H
#define PCC_STARTUP_H
#include <stdint.h>
/* Deepest stack use since reset, in bytes (the free stack is painted at start-up). */
uint32_t startup_stack_high_water(void);
#endif
