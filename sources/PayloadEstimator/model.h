/* PayloadEstimator: internal state (plain data, part of every FMU state snapshot). */
#ifndef MODEL_H
#define MODEL_H

#include <stdbool.h>
#include <stdint.h>

#include "lib/shovel_model.h"

#define MAX_FILTERS 128
#define FRICTION_DELAY_MAX 16 /* samples the drive's signals can be held back to meet the load pin's (its FIR's delay) */
#define NX 6 /* state: q = (theta1, theta2, d3), q' */

#define DRIVE_CHECK_RECENT 3 /* one-bridge blocks the drive check's disagreement is the mean of */
#define MAX_UNTARED 16 /* a truck's passes latched before the first tare, weighed again when it comes */

/* A pass latched with no tare yet (a shift's cold start): what it is weighed again from once the first tare comes. */
typedef struct {
    int pass;               /* its number in the truck */
    int flags;              /* its pass_flags at the latch */
    bool trusted;           /* at the latch (summed into the truck then) */
    double payload, sigma;  /* [kg] as latched; once revised, as revised */
    double suspended;       /* [kg] the estimate before the tare: payload + the tare it was latched with */
    double sigma_before_tare; /* [kg] its sigma without the tare's */
} UntaredPass;

/* The filters' states over the hypotheses, each quantity one row of MAX_FILTERS (the estimator's lanes read
 * consecutive filters: lib/lanes.h). */
typedef struct {
    double x[NX][MAX_FILTERS];
    double log_mu[MAX_FILTERS]; /* log of the hypothesis probability (floored) */
    double loglik[MAX_FILTERS]; /* accumulated log-likelihood since the bank's reset (not floored) */
    double nis[MAX_FILTERS];    /* normalised innovation squared of the latest update */
    double P[NX * NX][MAX_FILTERS]; /* each covariance group's P (covariance_groups of them) */
} Bank;

enum { DETECT_WAITING = 0, DETECT_LOADED_SWING = 1, DETECT_AT_TRUCK = 2, DETECT_RETURNING = 3 };

typedef struct {
    ShovelParams p;
    double rope_reference;   /* rope length at hoist motor angle 0 [m] */
    int n;                   /* filters in use */
    double hypothesis[MAX_FILTERS];       /* a loaded swing's payloads [kg] */
    double tare_hypothesis[MAX_FILTERS];  /* an empty swing's: the attachment's difference in payload terms [kg] */
    double bank_hypothesis[MAX_FILTERS];  /* the running bank's */
    int bank_mode;                        /* BANK_PASS or BANK_TARE */
    bool return_moving;                   /* the return swing has started */
    double tare, tare_var;                /* [kg], [kg^2] */
    double tare_estimate, tare_estimate_sigma; /* the latest empty swing's [kg] */
    bool tare_edge, at_edge;              /* the latest estimate lies on its hypotheses' edge */
    int tare_count, tare_status;
    int tare_rejected, tare_reject_reason; /* empty swings the tare did not take, and why the latest */
    Bank bank;
    int group_reference[MAX_FILTERS];     /* the filter whose Phi propagates it: the group's likeliest */
    double tension_mean;     /* the rope tension's running mean [N] */
    double bounce_in[2], bounce_out[2]; /* the bounce band-pass's last inputs and outputs [N] */
    double tension_var;      /* the variance of its output [N^2] */
    double rope_length;      /* drum to bail, at the latest sample [m] */
    bool tension_started;
    double theta2_guess;     /* warm start of the inverse kinematics [rad] */
    int phase;
    double stop_timer;       /* time the swing has been still [s] */
    double moved;            /* largest swing speed in the running phase [rad/s] */
    double tension_at_stop;  /* [N] */
    bool bank_running;
    int bank_method;         /* input method the bank runs on */
    int swing_flags;         /* PASS_* flags of the running loaded swing */
    double nis_sum;          /* sum of the weighted NIS over the running swing, and its count */
    int64_t nis_count;
    double sigma_statistical, attachment_mass; /* [kg] */
    int pass_flags, pass_method, truck_untrusted;
    bool pass_trusted;
    double payload, sigma, mean; /* [kg] */
    double pass_payload, pass_sigma, truck_payload; /* [kg] */
    int pass_count;
    double sigma_before_tare; /* [kg] the running estimate's sigma without the tare's */
    UntaredPass untared[MAX_UNTARED]; /* the current truck's passes latched before the first tare */
    int untared_count;
    int revised_count, emitted_count; /* of them weighed again at the first tare, and given out (one a sample) */
    int revisions;           /* passes weighed again since the start */
    bool last_truck_change;
    double loadpin_bad_time; /* how long the load pin has not been ok [s] */
    double held_tension;     /* its last good rope tension [N] */
    bool in_gap;             /* the running bank is bridging a load-pin fault: its samples are skipped */
    bool pin_out;            /* this sample's load-pin value is a held one or bridged over */
    bool resume;             /* the fault has ended: the bank's filters restart from the measurement, likelihoods kept */
    double hoist_friction_sum, hoist_torque_sum; /* |model friction|, |drive torque| over the bank's samples [N m] */
    double bounce_ratio_sum; /* sum over the bank's samples of (bounce rms / mean tension)^2, and their count */
    int64_t bounce_ratio_count;
    int64_t bank_samples, pin_out_samples; /* the running bank's samples, and those with the load pin not ok */
    double bias_sum; /* the running bank's sum of the load pin's rope_tension_bias_sigma, over bias_count samples */
    int64_t bias_count;
    double noise_ratio_sum; /* the running bank's sum of the pin noise's ratio (measured over the filters'), */
    int64_t noise_ratio_count; /* over this many samples */
    /* The hoist friction learned against the load pin: per block of moving samples the least-squares scale of the
     * model's friction to the observed one, then their mean and spread over the blocks (Welford). */
    double friction_block_mm, friction_block_mo; /* sums of f_model^2 and f_model f_observed [N^2 m^2] */
    int friction_block_count;
    int64_t friction_blocks;
    double friction_scale, friction_scale_m2;
    double drive_history[FRICTION_DELAY_MAX + 1][2]; /* the latest samples' hoist torque [N m] and speed [rad/s] */
    /* The hoist drive as a second tension sensor (the drive check): per block of moving samples the pin's and the
     * drive's tension summed, their relative difference; with both bridges its mean and spread over the blocks
     * (Welford), on one bridge the latest blocks'. */
    double check_pin_sum, check_drive_sum; /* [N] */
    int check_count;
    bool check_one_bridge;   /* the running block's mode */
    int64_t check_blocks;    /* both bridges' blocks */
    double check_mean, check_m2;
    int64_t check_one_blocks; /* one bridge's blocks since the switch */
    double check_recent[DRIVE_CHECK_RECENT]; /* the latest one-bridge blocks' differences */
    bool pin_disagrees;      /* on one bridge the pin has left the drive: latched until both bridges are back */
    double one_bridge_time;  /* [s] since the load pin went on one bridge */
    double empty_tension;    /* [N] the pin's tension in the return swings (low-passed), 0 before the first */
    int drive_head, drive_count;
    double field[3];         /* low-passed field currents: swing, crowd, hoist [A] */
    bool field_started;
    double start_time;       /* [s] */
    int64_t next_sample;
} ModelState;

#endif
