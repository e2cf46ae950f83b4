/* LoadPinProcessor: internal state (plain data, part of every FMU state snapshot). */
#ifndef MODEL_H
#define MODEL_H

#include <stdbool.h>
#include <stdint.h>

#include "lib/bilinear.h"
#include "lib/fir.h"

typedef struct {
    Grid2 table;        /* x: pin force P [N], y: load angle beta [rad], f: Vx, Vy [V/V] */
    double gain[2];     /* least-squares Kx, Ky [N per V/V] */
    Fir fir_tension, fir_angle;     /* filter_position 1 */
    Fir fir_bridge[2];             /* filter_position 2 */
    double good_filtered[2];        /* last good filtered Tp [N], alpha [rad] (filter_position 2) */
    bool have_good;     /* a good sample has been seen */
    int good_run;       /* consecutive good samples (up to FIR_MAX_TAPS): the filter has flushed a fault once past its order */
    double good[4];     /* last good P [N], beta [rad], Tp [N], alpha [rad] */
    double good_bridge[2];
    int channel_run[2]; /* consecutive samples (up to FIR_MAX_TAPS) each loop was in its measuring range */
    bool channel_failed[2]; /* a loop has failed (broken wire, short, NaN), its filter not yet flushed since */
    int one_bridge_age; /* samples since the latest one-bridge sample (filter_position 1), FIR_MAX_TAPS at most */
    int filtered_channel; /* the bridge the filtered tension was solved from alone (0 x, 1 y), -1 both */
    double filtered_beta;   /* [rad] its load angle */
    double filtered_bridge; /* [V/V] the bridge output it was solved from */
    double kinematic_history[FIR_MAX_TAPS]; /* kinematic_rope_angle [rad], newest at kinematic_head */
    int kinematic_head, kinematic_count;
    /* Self-calibration of the mounting offset: a Kalman filter on a random walk. */
    double offset, zero_angle;      /* mounting offset [rad]; zero-offset angle at 1 MN [rad] */
    double align_var[2][2];         /* their covariance */
    double noise_var;               /* per-sample variance of the angle difference [rad^2], measured */
    double last_raw_offset;         /* the latest single-sample offset [rad], for the noise from successive differences */
    double short_mean;              /* [rad], the jump detector's short mean */
    double block_sum[4];            /* the running block's sums: bridge x, y [V/V], kinematic alpha [rad], w^2 */
    int block_count;
    int64_t alignment_samples, alignment_blocks;
    int alignment_status, alignment_jumps;
    /* The raw tension's noise (noise_time): its latest good samples [N], how many in a row, the mean square of
     * their second difference over 6, relative to the filtered tension, and how many samples it holds. */
    double tension_recent[3];
    int tension_run;
    double tension_noise_var;
    int64_t tension_noise_samples;
    double start_time;  /* [s] */
    int64_t next_sample; /* index of the next sample instant start_time + k * sample_period */
} ModelState;

#endif
