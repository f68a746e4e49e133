/* The rig's logic (rig_core.h): receive, check, sample, report.  No I/O, no clock.
 *
 * The order inside a step is the Python rig's (hil/nodes/rig.py: handle() per frame,
 * then measure(), then publish()): the received frames at their arrival times, then the
 * timeouts and the temperature limit, then the encoder sample and the EncoderReport,
 * then the RigStatus when due.  Single precision only (the Cortex-M4F has no double
 * hardware): the angle in fixed point from the counts, the rate filter in float. */
#include "rig_core.h"

#include <string.h>

#include "rig_rules.h"
#include "sma_rig.h"
#include "sma_rig_protocol.h"

#define DISARMED SMA_RIG_RIG_STATUS_RIG_STATE_DISARMED_CHOICE
#define ARMED SMA_RIG_RIG_STATUS_RIG_STATE_ARMED_CHOICE
#define LATCHED_OFF SMA_RIG_RIG_STATUS_RIG_STATE_LATCHED_OFF_CHOICE
#define F_NONE SMA_RIG_RIG_STATUS_RIG_FAULT_NONE_CHOICE
#define F_CMD_TIMEOUT SMA_RIG_RIG_STATUS_RIG_FAULT_CMD_TIMEOUT_CHOICE
#define F_BOTH_DUTIES SMA_RIG_RIG_STATUS_RIG_FAULT_BOTH_DUTIES_CHOICE
#define F_OVERTEMP SMA_RIG_RIG_STATUS_RIG_FAULT_OVERTEMP_CHOICE
#define F_CTRL_STATUS_TIMEOUT SMA_RIG_RIG_STATUS_RIG_FAULT_CTRL_STATUS_TIMEOUT_CHOICE
#define F_CTRL_FAULT SMA_RIG_RIG_STATUS_RIG_FAULT_CTRL_FAULT_CHOICE
#define CTRL_IDLE SMA_RIG_CONTROLLER_STATUS_STATE_IDLE_CHOICE
#define CTRL_ARMED SMA_RIG_CONTROLLER_STATUS_STATE_ARMED_CHOICE
#define CTRL_FAULT SMA_RIG_CONTROLLER_STATUS_STATE_FAULT_CHOICE

#define REPORT_ID SMA_RIG_PROTO_ENCODER_REPORT_ID
#define STATUS_ID SMA_RIG_PROTO_RIG_STATUS_ID
#define COMMAND_ID SMA_RIG_PROTO_HEATER_COMMAND_ID
#define CTRL_STATUS_ID SMA_RIG_PROTO_CONTROLLER_STATUS_ID
/* mK per RigStatus.temp raw unit (0.1 K): folded at compile time */
#define MK_PER_TEMP_RAW ((int32_t)(SMA_RIG_PROTO_RIG_STATUS_TEMP_POS_SCALE * 1000.0f + 0.5f))
#define SENT_STALE_US ((int64_t)1 << 31)   /* sent_us holds 32 bits: older entries alias */

#ifdef RIG_MUTATION_TESTING
int rig_mutant = RIG_RULE_NONE;
#define RIG_RULE_NAME(name) #name,
const char *const rig_rule_names[RIG_RULE_COUNT] = {"NONE", RIG_RULES(RIG_RULE_NAME)};
#endif

static int64_t elapsed_us(uint64_t later, uint64_t earlier)   /* negative when earlier */
{
    return later >= earlier ? (int64_t)(later - earlier) : -(int64_t)(earlier - later);
}

static int32_t round_to_int(float x)       /* half away from zero; |x| < 2^31 */
{
    return (int32_t)(x >= 0.0f ? x + 0.5f : x - 0.5f);
}

static int32_t clamp_i32(int32_t v, int32_t lo, int32_t hi)
{
    return v < lo ? lo : v > hi ? hi : v;
}

/* Heaters off, LATCHED_OFF with `fault`; the first fault since start is kept, and while
 * latched the first of the latch is what RigStatus shows (hil/nodes/rig_mcu.py _off). */
static void latch(rig_state_t *s, uint8_t fault)
{
    if (RULE(LATCH_HEATERS_OFF)) {
        s->duty[RIG_WIRE_POS] = s->duty[RIG_WIRE_NEG] = 0;
    }
    if (s->first_fault == F_NONE || !RULE(FIRST_FAULT_KEPT)) {
        s->first_fault = fault;
    }
    if (s->state != LATCHED_OFF || s->fault == F_NONE || !RULE(LATCHED_FAULT_KEPT)) {
        s->fault = fault;
    }
    s->state = LATCHED_OFF;
    if (fault == F_OVERTEMP && RULE(OVERTEMP_OPENS_RELAY)) {
        s->relay_open = true;             /* for good: no re-arming with it open */
    }
}

static bool sent_valid(const rig_state_t *s, uint8_t seq)
{
    return (s->sent_valid[seq >> 3] >> (seq & 7u)) & 1u;
}

static void set_sent(rig_state_t *s, uint8_t seq, bool valid)
{
    uint8_t bit = (uint8_t)(1u << (seq & 7u));
    s->sent_valid[seq >> 3] = valid ? (uint8_t)(s->sent_valid[seq >> 3] | bit)
                                    : (uint8_t)(s->sent_valid[seq >> 3] & ~bit);
}

static void on_heater_command(rig_state_t *s, uint64_t t_us, const uint8_t *data)
{
    struct sma_rig_heater_command_t m;
    (void)sma_rig_heater_command_unpack(&m, data, SMA_RIG_PROTO_HEATER_COMMAND_LENGTH);
    bool known = sent_valid(s, m.echo);
    uint32_t since = (uint32_t)t_us - s->sent_us[m.echo];          /* modulo 2^32 */
    int64_t age_us = since <= INT32_MAX ? (int64_t)since : (int64_t)since - ((int64_t)1 << 32);
    if (known && RULE(ANSWER_ONCE)) {
        set_sent(s, m.echo, false);       /* each report answered once */
    }
    if (s->state != ARMED && RULE(CMD_ONLY_WHEN_ARMED)) {
        return;
    }
    if (m.duty_pos > 0u && m.duty_neg > 0u && RULE(BOTH_DUTIES)) {
        s->counts.rejected_cmds++;
        latch(s, F_BOTH_DUTIES);
        return;
    }
    bool heating = m.duty_pos > 0u || m.duty_neg > 0u;
    bool stale = (!known && RULE(UNKNOWN_REPORT)) ||
                 (known && age_us > s->cfg.max_command_age_us && RULE(STALE_BY_AGE));
    if (stale && (heating || !RULE(ZERO_DUTY_ALWAYS))) {
        s->counts.stale_commands++;       /* heating on an old or unknown report: refused */
        return;
    }
    s->duty[RIG_WIRE_POS] = m.duty_pos;
    s->duty[RIG_WIRE_NEG] = m.duty_neg;
    s->last_cmd_us = t_us;
    s->counts.commands_applied++;
}

static void on_controller_status(rig_state_t *s, uint64_t t_us, const uint8_t *data)
{
    struct sma_rig_controller_status_t m;
    (void)sma_rig_controller_status_unpack(&m, data, SMA_RIG_PROTO_CONTROLLER_STATUS_LENGTH);
    s->last_status_us = t_us;
    s->have_status = true;
    if ((s->state == DISARMED || s->state == LATCHED_OFF) && m.state == CTRL_ARMED &&
        (!s->relay_open || !RULE(NO_ARM_RELAY_OPEN)) && RULE(ARM_ON_STATUS_ARMED)) {
        s->state = ARMED;
        s->fault = F_NONE;
        if (RULE(ARM_RESTARTS_CMD_TIMER)) {
            s->last_cmd_us = t_us;
        }
    } else if (s->state == ARMED && m.state == CTRL_FAULT && RULE(CTRL_FAULT)) {
        latch(s, F_CTRL_FAULT);
    } else if (s->state == ARMED && m.state == CTRL_IDLE && RULE(CTRL_IDLE_DISARMS)) {
        s->state = DISARMED;              /* the controller's orderly disarm */
        s->duty[RIG_WIRE_POS] = s->duty[RIG_WIRE_NEG] = 0;
    }
}

static bool known_id(uint32_t id)
{
    for (unsigned i = 0; i < SMA_RIG_PROTO_MESSAGE_COUNT; i++) {
        if (sma_rig_proto_messages[i].id == id) {
            return true;
        }
    }
    return false;
}

/* One received frame (hil/nodes/base.py NodeBase.handle and the rig's handlers). */
static void handle(rig_state_t *s, const rig_rx_t *rx)
{
    const rig_frame_t *f = &rx->frame;
    rig_counts_t *c = &s->counts;
    if (!f->extended && (f->id == REPORT_ID || f->id == STATUS_ID) && RULE(OWN_ECHO_DROPPED)) {
        c->own_echoes++;                  /* a bus that hands a sender its own frames */
        return;
    }
    c->frames_received++;
    e2e_receiver_t *e2e = NULL;
    if (!f->extended && f->id == COMMAND_ID) {
        e2e = &s->rx_command;
    } else if (!f->extended && f->id == CTRL_STATUS_ID) {
        e2e = &s->rx_ctrl_status;
    } else if (!f->extended && known_id(f->id)) {
        c->ignored++;                     /* the protocol's, not for the rig */
        return;
    } else {
        c->unknown_id++;
        c->frames_rejected++;
        return;
    }
    if (e2e_check(e2e, f->data, f->len) != E2E_OK) {
        c->frames_rejected++;
        c->e2e_errors++;
        if (e2e == &s->rx_command && RULE(REJECTED_COUNTED)) {
            c->rejected_cmds++;
        }
        return;
    }
    if (e2e == &s->rx_command) {
        on_heater_command(s, rx->t_us, f->data);
    } else {
        on_controller_status(s, rx->t_us, f->data);
    }
}

/* The periodic checks (hil/nodes/rig_mcu.py RigMcu.check). */
static void check(rig_state_t *s, uint64_t now_us, const rig_inputs_t *in)
{
    uint64_t at = in->judge_us != 0u && RULE(JUDGE_AT_DRAIN) ? in->judge_us : now_us;
    const rig_config_t *cfg = &s->cfg;
    if (s->state == ARMED && RULE(CMD_TIMEOUT) &&
        elapsed_us(at, s->last_cmd_us) > cfg->command_timeout_us) {
        s->counts.timeouts++;
        latch(s, F_CMD_TIMEOUT);
    }
    if (s->state == ARMED && s->have_status && RULE(CTRL_STATUS_TIMEOUT) &&
        elapsed_us(at, s->last_status_us) > cfg->ctrl_status_timeout_us) {
        latch(s, F_CTRL_STATUS_TIMEOUT);
    }
    bool hot = false;
    for (int w = 0; w < RIG_WIRES; w++) {
        /* a wire whose thermistor cannot be read is treated as hot: the rig cannot protect
         * what it cannot measure (a board without thermistors must say so in its port) */
        hot = hot || (in->temp_valid[w] ? in->temp_mK[w] >= cfg->temp_limit_mK
                                        : RULE(TEMP_UNREADABLE));
    }
    if (hot && RULE(OVERTEMP)) {
        latch(s, F_OVERTEMP);
    }
    if (s->state != ARMED && (s->duty[RIG_WIRE_POS] || s->duty[RIG_WIRE_NEG]) &&
        RULE(NOT_ARMED_HEATERS_OFF)) {
        s->counts.heater_on_while_not_armed++;
        s->duty[RIG_WIRE_POS] = s->duty[RIG_WIRE_NEG] = 0;
    }
}

/* The encoder's sample: the rate is the backward difference over the time that elapsed,
 * through a first-order low-pass (backward Euler), as hil/physics/sensor.py computes it. */
static void sample(rig_state_t *s, uint64_t now_us, int32_t counts)
{
    const rig_config_t *cfg = &s->cfg;
    int64_t dt_us = s->primed ? elapsed_us(now_us, s->last_sample_us) : (int64_t)cfg->period_us;
    if ((s->primed || !RULE(RATE_PRIMED)) && dt_us > 0) {
        int64_t d = (int64_t)counts - s->prev_counts;     /* int32 -> float: one VCVT */
        float diff = (float)(int32_t)(d > INT32_MAX ? INT32_MAX : d < -INT32_MAX ? -INT32_MAX : d);
        if (dt_us == (int64_t)cfg->period_us || !RULE(RATE_ACTUAL_DT)) {
            float raw = diff * cfg->rate_per_count_nominal;
            s->rate = RULE(RATE_FILTER) ? cfg->rate_c1 * s->rate + cfg->rate_c2 * raw : raw;
        } else {
            float dt_s = (float)(int32_t)(dt_us > INT32_MAX ? INT32_MAX : dt_us) * 1e-6f;
            float raw = diff * cfg->rad_per_count / dt_s;
            s->rate = RULE(RATE_FILTER) ? (cfg->rate_tau_s * s->rate + dt_s * raw) /
                                          (cfg->rate_tau_s + dt_s) : raw;
        }
    }
    s->primed = true;
    s->prev_counts = counts;
    s->last_sample_us = now_us;
}

static void report(rig_state_t *s, int32_t counts, rig_frame_t *f)
{
    int64_t c = clamp_i32(counts, -s->cfg.count_limit, s->cfg.count_limit);
    int64_t mag = ((c < 0 ? -c : c) * s->cfg.angle_raw_per_count_q32 + ((int64_t)1 << 31)) >> 32;
    int32_t angle = (int32_t)(c < 0 ? -mag : mag);
    float rate = s->rate;
    if (RULE(ANGLE_CLAMP)) {
        angle = clamp_i32(angle, SMA_RIG_PROTO_ENCODER_REPORT_ANGLE_RAW_MIN,
                          SMA_RIG_PROTO_ENCODER_REPORT_ANGLE_RAW_MAX);
    }
    if (RULE(RATE_CLAMP)) {
        const float hi = SMA_RIG_PROTO_ENCODER_REPORT_RATE_RAW_MAX *
                         SMA_RIG_PROTO_ENCODER_REPORT_RATE_SCALE;
        const float lo = SMA_RIG_PROTO_ENCODER_REPORT_RATE_RAW_MIN *
                         SMA_RIG_PROTO_ENCODER_REPORT_RATE_SCALE;
        rate = rate < lo ? lo : rate > hi ? hi : rate;
    }
    struct sma_rig_encoder_report_t m = {
        .seq = s->seq,
        .angle = angle,
        .rate = (int16_t)round_to_int(rate / SMA_RIG_PROTO_ENCODER_REPORT_RATE_SCALE),
    };
    f->id = REPORT_ID;
    f->extended = false;
    f->len = (uint8_t)sma_rig_encoder_report_pack(f->data, &m, sizeof f->data);
    e2e_protect(&s->tx_report, f->data, f->len);
}

static uint16_t temp_raw(rig_state_t *s, const rig_inputs_t *in, int w)
{
    (void)s;
    if (!in->temp_valid[w]) {
        return 0;                         /* no sensor: 0, and the valid bit says so */
    }
    int32_t mK = in->temp_mK[w];
    if (RULE(TEMP_CLAMP)) {
        mK = clamp_i32(mK, SMA_RIG_PROTO_RIG_STATUS_TEMP_POS_RAW_MIN * MK_PER_TEMP_RAW,
                       SMA_RIG_PROTO_RIG_STATUS_TEMP_POS_RAW_MAX * MK_PER_TEMP_RAW);
    }
    return (uint16_t)((mK + (mK < 0 ? -MK_PER_TEMP_RAW : MK_PER_TEMP_RAW) / 2) / MK_PER_TEMP_RAW);
}

static void status(rig_state_t *s, const rig_inputs_t *in, rig_frame_t *f)
{
    bool readback = RULE(HEATER_READBACK) && !s->relay_open;
    uint32_t rejected = s->counts.rejected_cmds;
    struct sma_rig_rig_status_t m = {
        .heater_pos_on = readback && s->duty[RIG_WIRE_POS] > 0u,
        .heater_neg_on = readback && s->duty[RIG_WIRE_NEG] > 0u,
        .rig_state = s->state,
        .temp_pos_valid = in->temp_valid[RIG_WIRE_POS],
        .temp_neg_valid = in->temp_valid[RIG_WIRE_NEG],
        .temp_pos = temp_raw(s, in, RIG_WIRE_POS),
        .temp_neg = temp_raw(s, in, RIG_WIRE_NEG),
        .rig_fault = s->fault,
        .rejected_cmds = (uint8_t)(rejected > 255u && RULE(REJECTED_SATURATES) ? 255u : rejected),
    };
    f->id = STATUS_ID;
    f->extended = false;
    f->len = (uint8_t)sma_rig_rig_status_pack(f->data, &m, sizeof f->data);
    e2e_protect(&s->tx_status, f->data, f->len);
}

void rig_init(rig_state_t *s, const rig_config_t *cfg)
{
    memset(s, 0, sizeof *s);
    s->cfg = *cfg;
    if (s->cfg.status_every == 0u) {
        s->cfg.status_every = 1u;
    }
    s->state = RULE(START_DISARMED) ? DISARMED : ARMED;
    s->fault = s->first_fault = F_NONE;
    e2e_sender_init(&s->tx_report, SMA_RIG_PROTO_ENCODER_REPORT_DATA_ID);
    e2e_sender_init(&s->tx_status, SMA_RIG_PROTO_RIG_STATUS_DATA_ID);
    uint8_t tol = (uint8_t)(cfg->counter_tolerance > 14u ? 14u : cfg->counter_tolerance);
    e2e_receiver_init(&s->rx_command, SMA_RIG_PROTO_HEATER_COMMAND_DATA_ID,
                      SMA_RIG_PROTO_HEATER_COMMAND_LENGTH, tol, sma_rig_heater_command_in_range);
    e2e_receiver_init(&s->rx_ctrl_status, SMA_RIG_PROTO_CONTROLLER_STATUS_DATA_ID,
                      SMA_RIG_PROTO_CONTROLLER_STATUS_LENGTH, tol,
                      sma_rig_controller_status_in_range);
}

static void forget_stale_reports(rig_state_t *s, uint64_t t_us)
{
    if (s->stepped && elapsed_us(t_us, s->last_step_us) >= SENT_STALE_US) {
        memset(s->sent_valid, 0, sizeof s->sent_valid);   /* a stall of over 35 minutes */
    }
}

void rig_receive(rig_state_t *s, const rig_rx_t *rx)
{
    forget_stale_reports(s, rx->t_us);
    handle(s, rx);
}

void rig_step(rig_state_t *s, uint64_t now_us, const rig_inputs_t *in, rig_outputs_t *out)
{
    forget_stale_reports(s, now_us);
    s->stepped = true;
    s->last_step_us = now_us;
    for (size_t i = 0; i < in->n_frames; i++) {
        handle(s, &in->frames[i]);
    }
    check(s, now_us, in);
    sample(s, now_us, in->encoder_counts);
    if (RULE(SEQ_PER_REPORT)) {
        s->seq = (uint8_t)(s->seq + 1u);
    }
    out->n_frames = 0;
    report(s, in->encoder_counts, &out->frames[out->n_frames++]);
    s->sent_us[s->seq] = (uint32_t)now_us;
    set_sent(s, s->seq, true);
    if (s->ticks % s->cfg.status_every == 0u || !RULE(STATUS_PERIOD)) {
        status(s, in, &out->frames[out->n_frames++]);
    }
    s->ticks++;
    out->duty[RIG_WIRE_POS] = s->duty[RIG_WIRE_POS];
    out->duty[RIG_WIRE_NEG] = s->duty[RIG_WIRE_NEG];
    out->relay_open = s->relay_open;
}
