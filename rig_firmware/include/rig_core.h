/* The rig microcontroller's logic: a pure step function, no I/O, no clock, no chip.
 *
 *     rig_step(state, now_us, inputs) -> outputs
 *
 * inputs: the frames received since the last step (each with its arrival time), the
 * encoder's counts, each wire's temperature; outputs: the frames to send, both heater
 * duties, the main relay.  The rules are those of the Python rig (hil/nodes/rig_mcu.py
 * in front of hil/nodes/rig.py; docs/protocol.md, "Timing and timeouts"), and
 * tests/test_fw_core.py checks the two equal step by step:
 *
 * - DISARMED at start: heaters off, reports and status sent;
 * - a valid ControllerStatus ARMED arms (from DISARMED or LATCHED_OFF), never with the
 *   relay open; the command timeout then runs from the arming;
 * - ControllerStatus FAULT while armed latches CTRL_FAULT; IDLE while armed disarms
 *   (heaters off, nothing latched);
 * - no applied HeaterCommand for command_timeout_us: CMD_TIMEOUT; no valid
 *   ControllerStatus for ctrl_status_timeout_us: CTRL_STATUS_TIMEOUT; both duties
 *   non-zero: BOTH_DUTIES; a wire at temp_limit_mK, or one whose temperature cannot be
 *   read: OVERTEMP and the relay opens for good;
 *   each latch turns the heaters off at once and the first fault since start is kept;
 * - a heating command answering a report older than max_command_age_us, or one this rig
 *   did not send, or one already answered, is refused; a zero-duty command is always
 *   applied;
 * - frames are checked (length, CRC, counter, range; e2e.h); a rejected HeaterCommand
 *   counts in RigStatus.rejected_cmds (saturating at 255);
 * - every step sends an EncoderReport (seq +1), every status_every-th a RigStatus (from
 *   the first step), after the step's checks.
 *
 * Units: time µs (uint64, the HAL's clock), duty 1e-4 (HeaterCommand's raw value: 10000
 * is full), temperature mK above ambient, angle in encoder counts. */
#ifndef RIG_CORE_H
#define RIG_CORE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "e2e.h"
#include "rig_frame.h"

enum { RIG_WIRE_POS = 0, RIG_WIRE_NEG = 1, RIG_WIRES = 2 };
#define RIG_DUTY_FULL 10000u
#define RIG_MAX_TX 2u                  /* an EncoderReport, a RigStatus */

/* The configuration; generated from a bench file into rig_config.h (RIG_CONFIG_INIT,
 * python rig_firmware/gen.py; the fields in docs/firmware.md, "Configuration"). */
typedef struct {
    uint32_t period_us;                /* the step period (the nominal encoder sample time) */
    uint32_t status_every;             /* a RigStatus every this many steps */
    int64_t command_timeout_us;        /* latched when longer than this without a command */
    int64_t ctrl_status_timeout_us;    /* ... without a valid ControllerStatus */
    int64_t max_command_age_us;        /* heating must answer a report at most this old */
    uint32_t counter_tolerance;        /* E2E: lost frames tolerated */
    int32_t temp_limit_mK;             /* a wire at or above it: OVERTEMP */
    int64_t angle_raw_per_count_q32;   /* EncoderReport.angle raw (1e-7 rad) per count, Q32 */
    int32_t count_limit;               /* |counts| beyond this: the angle's range anyway */
    float rad_per_count;
    float rate_per_count_nominal;      /* rad/s per count of difference over one period */
    float rate_c1, rate_c2;            /* the rate low-pass at the nominal period */
    float rate_tau_s;                  /* its time constant, for a late sample */
} rig_config_t;

typedef struct {
    const rig_rx_t *frames;            /* in arrival order */
    size_t n_frames;
    int32_t encoder_counts;            /* angle = counts * 2 pi / counts_per_rev */
    int32_t temp_mK[RIG_WIRES];        /* above ambient */
    bool temp_valid[RIG_WIRES];        /* false: the thermistor failed: OVERTEMP (fail safe) */
    uint64_t judge_us;                 /* where the timeouts are judged: the instant the
                                          drain of received frames began; 0: now_us */
} rig_inputs_t;

typedef struct {
    rig_frame_t frames[RIG_MAX_TX];
    size_t n_frames;
    uint16_t duty[RIG_WIRES];          /* 0..RIG_DUTY_FULL */
    bool relay_open;                   /* true: no power reaches either wire */
} rig_outputs_t;

typedef struct {
    uint32_t frames_received, frames_rejected, e2e_errors, own_echoes, unknown_id, ignored;
    uint32_t commands_applied, timeouts, rejected_cmds, stale_commands;
    uint32_t heater_on_while_not_armed;     /* must stay 0 */
} rig_counts_t;

typedef struct {
    rig_config_t cfg;
    uint8_t state, fault, first_fault;      /* RigStatus.rig_state / rig_fault values */
    bool relay_open;
    uint16_t duty[RIG_WIRES];
    uint64_t last_cmd_us, last_status_us;
    bool have_status;
    uint8_t seq;                            /* the last EncoderReport's */
    uint32_t ticks;
    uint32_t sent_us[256];                  /* when each seq was last sent (low 32 bits) */
    uint8_t sent_valid[32];                 /* and whether it is unanswered */
    uint64_t last_step_us;
    bool stepped;
    int32_t prev_counts;                    /* the encoder's previous sample */
    uint64_t last_sample_us;
    bool primed;
    float rate;                             /* rad/s, filtered */
    e2e_sender_t tx_report, tx_status;
    e2e_receiver_t rx_command, rx_ctrl_status;
    rig_counts_t counts;
} rig_state_t;

void rig_init(rig_state_t *s, const rig_config_t *cfg);
/* One frame, handled at its arrival (rx->t_us) exactly as rig_step handles each of its
 * frames: a port calls it between steps, as a receive interrupt would, so that a command
 * reaches the heaters the moment it arrives (s->duty, s->relay_open), as on the Python rig;
 * the frames a step is given are those not handled so.  Never sends anything. */
void rig_receive(rig_state_t *s, const rig_rx_t *rx);
void rig_step(rig_state_t *s, uint64_t now_us, const rig_inputs_t *in, rig_outputs_t *out);

#endif
