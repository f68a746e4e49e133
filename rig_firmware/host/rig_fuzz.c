/* Drives the rig core and the main iteration from a byte stream on stdin, checking the
 * rig's invariants after every step; built with -fsanitize=address,undefined by
 * `make sanitize` and fed by tests/test_fw_sanitize.py with the equality test's sequences
 * and with random bytes.  Any input is valid: it is read as records until it ends.
 *
 *   optional header "CFG1" + rig_config_t's fields (the test's benches), else
 *   rig_config.h's; then records, each an op byte (its value mod 4):
 *     0 frame : u8 flags (bit 0 extended), u32 id, u8 len (any), 8 data bytes,
 *               u32 µs before the next step (its arrival)
 *     1 step  : u32 dt_us, i32 counts, i32 temp_pos_mK, i32 temp_neg_mK,
 *               u8 valid bits, u16 judge µs before now (0: not given)
 *     2 serial: u8 n, n bytes into the serial link of a rig_app, then one iteration
 *     3 app   : the pending frames into the scripted HAL's CAN queue, one iteration
 *
 * Exit status 0 and one summary line when every invariant held; abort() otherwise. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "e2e.h"
#include "hal_script.h"
#include "rig_config.h"
#include "rig_core.h"
#include "rig_main.h"

#define MAX_PENDING 32u

static const uint8_t *in_p;
static size_t in_n;

static uint64_t take(size_t n)            /* little-endian; zeros past the end */
{
    uint64_t v = 0;
    for (size_t i = 0; i < n; i++) {
        uint64_t b = in_n ? (in_n--, *in_p++) : 0u;
        v |= b << (8u * i);
    }
    return v;
}

static void require(int ok, const char *what, unsigned long step)
{
    if (!ok) {
        fprintf(stderr, "rig_fuzz: invariant broken at step %lu: %s\n", step, what);
        abort();
    }
}

static void check_outputs(const rig_state_t *s, const rig_outputs_t *o, uint8_t seq_before,
                          bool relay_before, unsigned long step)
{
    require(o->n_frames == 1u || o->n_frames == 2u, "one report, at most one status", step);
    const rig_frame_t *r = &o->frames[0];
    require(r->id == 0x110u && r->len == 8u && !r->extended, "EncoderReport first", step);
    require(e2e_p02_crc(r->data, r->len, 0x1Au) == r->data[0], "report CRC", step);
    require(r->data[2] == (uint8_t)(seq_before + 1u), "seq +1 per report", step);
    if (o->n_frames == 2u) {
        const rig_frame_t *st = &o->frames[1];
        require(st->id == 0x140u && st->len == 8u, "RigStatus second", step);
        require(e2e_p02_crc(st->data, st->len, 0x3Cu) == st->data[0], "status CRC", step);
    }
    require(o->duty[0] <= RIG_DUTY_FULL && o->duty[1] <= RIG_DUTY_FULL, "duty <= 1", step);
    require(!(o->duty[0] && o->duty[1]), "never both wires", step);
    require(s->state == 1u || (!o->duty[0] && !o->duty[1]), "heaters off unless armed", step);
    require(!o->relay_open || (!o->duty[0] && !o->duty[1]), "relay open: heaters off", step);
    require(!relay_before || o->relay_open, "the relay stays open", step);
    require(s->counts.heater_on_while_not_armed == 0u, "no heater on while not armed", step);
}

int main(void)
{
    static uint8_t buf[1u << 22];
    in_n = fread(buf, 1, sizeof buf, stdin);
    in_p = buf;
    rig_config_t cfg = RIG_CONFIG_INIT;
    if (in_n >= 4u && memcmp(in_p, "CFG1", 4) == 0) {
        in_p += 4;
        in_n -= 4;
        cfg.period_us = (uint32_t)take(4);
        cfg.status_every = (uint32_t)take(4);
        cfg.command_timeout_us = (int64_t)take(8);
        cfg.ctrl_status_timeout_us = (int64_t)take(8);
        cfg.max_command_age_us = (int64_t)take(8);
        cfg.counter_tolerance = (uint32_t)take(4);
        cfg.temp_limit_mK = (int32_t)take(4);
        cfg.angle_raw_per_count_q32 = (int64_t)take(8);
        cfg.count_limit = (int32_t)take(4);
        float *f[] = {&cfg.rad_per_count, &cfg.rate_per_count_nominal, &cfg.rate_c1,
                      &cfg.rate_c2, &cfg.rate_tau_s};
        for (size_t i = 0; i < sizeof f / sizeof f[0]; i++) {
            uint32_t bits = (uint32_t)take(4);
            memcpy(f[i], &bits, sizeof bits);
        }
    }
    static rig_state_t core;
    static rig_app_t app;
    rig_init(&core, &cfg);
    hal_script_reset();
    rig_app_init(&app, &cfg, RIG_LINK_CAN | RIG_LINK_SERIAL);
    rig_rx_t pending[MAX_PENDING];
    uint32_t back_us[MAX_PENDING];
    size_t n_pending = 0;
    uint64_t now_us = 1000u;
    unsigned long steps = 0, iterations = 0;
    while (in_n > 0u) {
        unsigned op = (unsigned)(take(1) % 4u);
        switch (op) {
        case 0: {
            rig_rx_t rx = {0};
            uint8_t flags = (uint8_t)take(1);
            rx.frame.extended = flags & 1u;
            rx.frame.id = (uint32_t)take(4);
            rx.frame.len = (uint8_t)take(1);
            for (int i = 0; i < 8; i++) {
                rx.frame.data[i] = (uint8_t)take(1);
            }
            uint32_t back = (uint32_t)take(4);
            if (n_pending < MAX_PENDING) {
                back_us[n_pending] = back;
                pending[n_pending++] = rx;
            }
            break;
        }
        case 1: {
            now_us += (uint32_t)take(4);
            rig_inputs_t in = {.frames = pending, .n_frames = n_pending};
            in.encoder_counts = (int32_t)take(4);
            in.temp_mK[0] = (int32_t)take(4);
            in.temp_mK[1] = (int32_t)take(4);
            uint8_t valid = (uint8_t)take(1);
            in.temp_valid[0] = valid & 1u;
            in.temp_valid[1] = (valid >> 1) & 1u;
            uint16_t judge_back = (uint16_t)take(2);
            in.judge_us = judge_back && judge_back < now_us ? now_us - judge_back : 0u;
            for (size_t i = 0; i < n_pending; i++) {
                pending[i].t_us = back_us[i] < now_us ? now_us - back_us[i] : now_us;
            }
            uint8_t seq = core.seq;
            bool relay = core.relay_open;
            rig_outputs_t out;
            rig_step(&core, now_us, &in, &out);
            check_outputs(&core, &out, seq, relay, ++steps);
            n_pending = 0;
            break;
        }
        case 2:
        case 3: {
            uint8_t bytes[256];
            size_t n = 0;
            if (op == 2u) {
                n = (size_t)take(1);
                for (size_t i = 0; i < n; i++) {
                    bytes[i] = (uint8_t)take(1);
                }
                hal_script_push_serial(bytes, n);
            } else {
                for (size_t i = 0; i < n_pending; i++) {
                    pending[i].t_us = now_us;
                    (void)hal_script_push_can(&pending[i]);
                }
                n_pending = 0;
            }
            now_us += cfg.period_us;
            hal_script_set_time(now_us);
            uint8_t seq = app.core.seq;
            bool relay = app.core.relay_open;
            rig_main_iteration(&app);
            check_outputs(&app.core, &app.out, seq, relay, ++iterations);
            require(hal_script_pwm(0) == app.out.duty[0] && hal_script_pwm(1) == app.out.duty[1],
                    "the PWM is what the step decided", iterations);
            require(hal_script_relay_open() == app.out.relay_open, "the relay too", iterations);
            rig_frame_t sent[HAL_SCRIPT_FRAMES];
            (void)hal_script_pop_can(sent, HAL_SCRIPT_FRAMES);
            (void)hal_script_pop_serial(bytes, sizeof bytes);
            break;
        }
        }
    }
    printf("steps %lu state %u fault %u first_fault %u received %u rejected %u applied %u "
           "iterations %lu\n", steps, core.state, core.fault, core.first_fault,
           (unsigned)core.counts.frames_received, (unsigned)core.counts.frames_rejected,
           (unsigned)core.counts.commands_applied, iterations);
    return 0;
}
