#include "semihost.h"

#include <string.h>

#define SYS_WRITE0 0x04
#define SYS_EXIT 0x18
#define ADP_STOPPED_APPLICATION_EXIT 0x20026
#define ADP_STOPPED_RUN_TIME_ERROR 0x20023

static int semihost(int op, const void *arg) {
    int ret;
    __asm__ volatile("mov r0, %1\n\tmov r1, %2\n\tbkpt 0xAB\n\tmov %0, r0"
                     : "=r"(ret)
                     : "r"(op), "r"(arg)
                     : "r0", "r1", "memory");
    return ret;
}

void sh_puts(const char *s) { semihost(SYS_WRITE0, s); }

void sh_exit(int failed) {
    semihost(SYS_EXIT, (const void *)(uintptr_t)(failed ? ADP_STOPPED_RUN_TIME_ERROR : ADP_STOPPED_APPLICATION_EXIT));
    for (;;) {
    }
}

static char line[256];
static unsigned len;

static void put(char c) {
    if (len < sizeof line - 2) line[len++] = c;
}

void line_str(const char *s) {
    while (*s) put(*s++);
}

void line_int(long v) {
    char buf[24];
    int n = 0;
    unsigned long m = v < 0 ? 0ul - (unsigned long)v : (unsigned long)v;
    if (v < 0) put('-');
    do {
        buf[n++] = (char)('0' + m % 10u);
        m /= 10u;
    } while (m);
    while (n) put(buf[--n]);
}

void line_hex(uint32_t v) {
    int i;
    for (i = 7; i >= 0; --i) put("0123456789abcdef"[(v >> (4 * i)) & 0xFu]);
}

void line_real(float x) {
    uint32_t bits;
    memcpy(&bits, &x, sizeof bits);
    line_hex(bits);
}

void line_end(void) {
    line[len++] = '\n';
    line[len] = '\0';
    sh_puts(line);
    len = 0;
}
