/* The rod-model estimator (pcc_rod_est.h) on recorded readings, timed: what a C program embedding
 * it does at each period, and the C figure of scripts/bench_rod_estimation.py.
 *
 *   rod_est_replay READINGS.bin DT [tensions] [offsets] [tip] [NAME=VALUE ...]
 *
 * READINGS.bin: float64 little-endian rows of 3 N_SECTIONS accelerometer values (m/s^2, in the IMUs'
 * frames), N_TENDONS encoder lengths (m), with "tensions" N_TENDONS tensions (N) and with "tip" a
 * tip tracker's 3 coordinates (m); the first row's encoders home the estimator. DT: the period
 * between rows (s). NAME=VALUE sets a field of pcc_rod_est_settings (accel_noise, attitude_error,
 * length_error, tension_noise, force_walk, offset_walk, initial_force, initial_offset, step_tol,
 * tracker_noise, response_time, force_rate_walk, max_iterations, refactor_every).
 * Per row, one line: status iterations jacobians update_ns fx fy fz tip_x tip_y tip_z. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "pcc_rod_est.h"

#define MAX_ROWS 100000
#define NA (3 * PCC_ST_N_SECTIONS)
#define NM PCC_ST_N_TENDONS

static pcc_rod_est est; /* large: static, not on the stack */
static double row[NA + 2 * NM + 3];

static long long now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long long)t.tv_sec * 1000000000LL + t.tv_nsec;
}

static int set(pcc_rod_est_settings *s, const char *arg) {
    static const char *names[] = {"accel_noise", "attitude_error", "length_error", "tension_noise", "force_walk",
                                  "offset_walk", "initial_force", "initial_offset", "step_tol", "tracker_noise",
                                  "response_time", "force_rate_walk"};
    double *fields[12];
    const char *eq = strchr(arg, '=');
    size_t i, n = eq ? (size_t)(eq - arg) : 0;
    char *end;
    double v;
    if (!eq) return 1;
    v = strtod(eq + 1, &end);
    if (*end || end == eq + 1) return 1;
    fields[0] = &s->accel_noise;
    fields[1] = &s->attitude_error;
    fields[2] = &s->length_error;
    fields[3] = &s->tension_noise;
    fields[4] = &s->force_walk;
    fields[5] = &s->offset_walk;
    fields[6] = &s->initial_force;
    fields[7] = &s->initial_offset;
    fields[8] = &s->step_tol;
    fields[9] = &s->tracker_noise;
    fields[10] = &s->response_time;
    fields[11] = &s->force_rate_walk;
    for (i = 0; i < 12; ++i)
        if (strlen(names[i]) == n && !strncmp(arg, names[i], n)) {
            *fields[i] = v;
            return 0;
        }
    if (n == 14 && !strncmp(arg, "max_iterations", n)) {
        s->max_iterations = (int)v;
        return 0;
    }
    if (n == 14 && !strncmp(arg, "refactor_every", n)) {
        s->refactor_every = (int)v;
        return 0;
    }
    return 1;
}

int main(int argc, char **argv) {
    pcc_rod_est_settings s;
    FILE *f;
    double dt, theta[PCC_RE_NT], tip[3];
    int i, rows = 0, width;
    if (argc < 3) {
        fprintf(stderr, "usage: rod_est_replay READINGS.bin DT [tensions] [offsets] [tip] [NAME=VALUE ...]\n");
        return 2;
    }
    dt = strtod(argv[2], NULL);
    pcc_rod_est_default_settings(&s);
    for (i = 3; i < argc; ++i) {
        if (!strcmp(argv[i], "tensions")) {
            s.measure_tensions = 1;
        } else if (!strcmp(argv[i], "offsets")) {
            s.estimate_offsets = 1;
        } else if (!strcmp(argv[i], "tip")) {
            s.measure_tip = 1;
        } else if (set(&s, argv[i])) {
            fprintf(stderr, "rod_est_replay: error: %s is not NAME=VALUE of a setting\n", argv[i]);
            return 2;
        }
    }
    if (pcc_rod_est_init(&est, &s) != PCC_RE_SOLVED) {
        fprintf(stderr, "rod_est_replay: error: the settings are out of range, or the model has no rest\n");
        return 2;
    }
    f = fopen(argv[1], "rb");
    if (!f) {
        fprintf(stderr, "rod_est_replay: error: cannot open %s\n", argv[1]);
        return 2;
    }
    width = NA + NM + (s.measure_tensions ? NM : 0) + (s.measure_tip ? 3 : 0);
    while (rows < MAX_ROWS && fread(row, sizeof(double), (size_t)width, f) == (size_t)width) {
        pcc_rod_est_info info;
        long long t0;
        int rc;
        if (rows == 0 && pcc_rod_est_home(&est, row + NA) != PCC_RE_SOLVED) {
            fprintf(stderr, "rod_est_replay: error: the first row's encoders do not home the estimator\n");
            fclose(f);
            return 2;
        }
        t0 = now_ns();
        rc = pcc_rod_est_step(&est, row, row + NA, s.measure_tensions ? row + NA + NM : NULL,
                              s.measure_tip ? row + width - 3 : NULL, dt, &info);
        t0 = now_ns() - t0;
        if (rc < 0) {
            fprintf(stderr, "rod_est_replay: error: row %d refused (status %d)\n", rows, rc);
            fclose(f);
            return 2;
        }
        pcc_rod_est_estimate(&est, NULL, theta, NULL, tip, NULL, NULL, NULL, NULL);
        printf("%d %d %d %lld %.9g %.9g %.9g %.9g %.9g %.9g\n", info.status, info.iterations, info.jacobians, t0,
               theta[0], theta[1], theta[2], tip[0], tip[1], tip[2]);
        ++rows;
    }
    fclose(f);
    return rows > 0 ? 0 : 2;
}
