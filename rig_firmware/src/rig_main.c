/* One iteration of the rig's main loop (rig_main.h), on the HAL (hal.h). */
#include "rig_main.h"

#include "hal.h"

void rig_app_init(rig_app_t *app, const rig_config_t *cfg, unsigned links)
{
    rig_init(&app->core, cfg);
    serial_deframer_init(&app->deframer);
    app->links = links;
    app->serial_sync = true;           /* end whatever partial frame the peer holds */
    app->counts = (rig_app_counts_t){0};
    hal_pwm_set(RIG_WIRE_POS, 0);
    hal_pwm_set(RIG_WIRE_NEG, 0);
    hal_relay_set(app->core.relay_open);
}

static size_t drain_serial(rig_app_t *app, size_t n)
{
    uint8_t chunk[32];
    size_t k;
    while ((k = hal_serial_recv(chunk, sizeof chunk)) > 0u) {
        uint64_t t_us = hal_time_us();
        for (size_t i = 0; i < k; i++) {
            rig_frame_t f;
            if (serial_deframer_push(&app->deframer, chunk[i], &f) != DEFRAME_FRAME) {
                continue;
            }
            if (n == RIG_MAX_RX) {
                app->counts.rx_overflow++;
                continue;
            }
            app->rx[n].frame = f;
            app->rx[n].t_us = t_us;
            n++;
        }
    }
    return n;
}

static void send(rig_app_t *app, const rig_frame_t *f)
{
    if (app->links & RIG_LINK_CAN) {
        if (!hal_can_send(f)) {
            app->counts.send_errors++;
        }
    }
    if (app->links & RIG_LINK_SERIAL) {
        uint8_t wire[1u + SERIAL_MAX_WIRE];
        size_t at = app->serial_sync ? 1u : 0u;
        wire[0] = 0u;
        size_t n = serial_encode_frame(f, &wire[at]) + at;
        app->serial_sync = hal_serial_send(wire, n) != n;
        if (app->serial_sync) {
            app->counts.send_errors++;
        }
    }
}

static size_t drain(rig_app_t *app)
{
    size_t n = 0;
    if (app->links & RIG_LINK_CAN) {
        while (n < RIG_MAX_RX && hal_can_recv(&app->rx[n])) {
            n++;
        }
    }
    if (app->links & RIG_LINK_SERIAL) {
        n = drain_serial(app, n);
    }
    return n;
}

static void set_outputs(const rig_state_t *s)
{
    /* the duties first: a latch turns the heaters off in the same call as the relay */
    for (int w = 0; w < RIG_WIRES; w++) {
        hal_pwm_set(w, s->duty[w]);
    }
    hal_relay_set(s->relay_open);
}

void rig_main_receive(rig_app_t *app)
{
    size_t n = drain(app);
    for (size_t i = 0; i < n; i++) {
        rig_receive(&app->core, &app->rx[i]);
    }
    if (n > 0u) {
        set_outputs(&app->core);
    }
}

void rig_main_iteration(rig_app_t *app)
{
    uint64_t drained_us = hal_time_us();
    size_t n = drain(app);
    rig_inputs_t in = {.frames = app->rx, .n_frames = n, .judge_us = drained_us};
    in.encoder_counts = hal_encoder_counts();
    for (int w = 0; w < RIG_WIRES; w++) {
        in.temp_valid[w] = hal_temperature_mK(w, &in.temp_mK[w]);
    }
    rig_outputs_t *out = &app->out;
    rig_step(&app->core, hal_time_us(), &in, out);
    set_outputs(&app->core);              /* out->duty and relay_open are the core's */
    for (size_t i = 0; i < out->n_frames; i++) {
        send(app, &out->frames[i]);
    }
    app->counts.iterations++;
}
