/* ARM semihosting (QEMU -semihosting): text output and exit, no libc stdio, no heap. */
#ifndef PCC_SEMIHOST_H
#define PCC_SEMIHOST_H
#include <stdint.h>

void sh_puts(const char *s);          /* write a NUL-terminated string to the host console */
void sh_exit(int failed);             /* stop the emulator: exit status 0, or 1 when failed */

/* A line buffer: append text, integers and exact float bit patterns, then emit. */
void line_str(const char *s);
void line_int(long v);
void line_hex(uint32_t v);            /* 8 hex digits */
void line_real(float x);              /* the IEEE-754 bits of x as 8 hex digits */
void line_end(void);                  /* newline and write */

#endif
