/* The scripted HAL (hal_script.h): fixed queues, no allocation. */
#include "hal_script.h"

#include <string.h>

#include "hal.h"

static struct {
    uint64_t now_us;
    int32_t counts, temp_mK[2];
    bool temp_valid[2];
    rig_rx_t can_rx[HAL_SCRIPT_FRAMES];
    size_t can_rx_head, can_rx_n;
    rig_frame_t can_tx[HAL_SCRIPT_FRAMES];
    size_t can_tx_n;
    uint8_t ser_rx[HAL_SCRIPT_BYTES], ser_tx[HAL_SCRIPT_BYTES];
    size_t ser_rx_head, ser_rx_n, ser_tx_n;
    bool refuse_can;
    size_t serial_limit;
    uint16_t pwm[2];
    bool relay_open;
} h;

void hal_script_reset(void)
{
    memset(&h, 0, sizeof h);
    h.serial_limit = (size_t)-1;
}

void hal_script_set_time(uint64_t t_us) { h.now_us = t_us; }

void hal_script_set_sensors(int32_t counts, int32_t temp_pos_mK, bool pos_valid,
                            int32_t temp_neg_mK, bool neg_valid)
{
    h.counts = counts;
    h.temp_mK[0] = temp_pos_mK;
    h.temp_mK[1] = temp_neg_mK;
    h.temp_valid[0] = pos_valid;
    h.temp_valid[1] = neg_valid;
}

bool hal_script_push_can(const rig_rx_t *rx)
{
    if (h.can_rx_n == HAL_SCRIPT_FRAMES) {
        return false;
    }
    h.can_rx[(h.can_rx_head + h.can_rx_n++) % HAL_SCRIPT_FRAMES] = *rx;
    return true;
}

size_t hal_script_push_serial(const uint8_t *bytes, size_t n)
{
    size_t k = 0;
    for (; k < n && h.ser_rx_n < HAL_SCRIPT_BYTES; k++) {
        h.ser_rx[(h.ser_rx_head + h.ser_rx_n++) % HAL_SCRIPT_BYTES] = bytes[k];
    }
    return k;
}

void hal_script_refuse_sends(bool can, size_t serial_limit)
{
    h.refuse_can = can;
    h.serial_limit = serial_limit;
}

size_t hal_script_pop_can(rig_frame_t *out, size_t cap)
{
    size_t n = h.can_tx_n < cap ? h.can_tx_n : cap;
    memcpy(out, h.can_tx, n * sizeof *out);
    memmove(h.can_tx, &h.can_tx[n], (h.can_tx_n - n) * sizeof *out);
    h.can_tx_n -= n;
    return n;
}

size_t hal_script_pop_serial(uint8_t *out, size_t cap)
{
    size_t n = h.ser_tx_n < cap ? h.ser_tx_n : cap;
    memcpy(out, h.ser_tx, n);
    memmove(h.ser_tx, &h.ser_tx[n], h.ser_tx_n - n);
    h.ser_tx_n -= n;
    return n;
}

uint16_t hal_script_pwm(int wire) { return h.pwm[wire & 1]; }
bool hal_script_relay_open(void) { return h.relay_open; }

/* -- hal.h ------------------------------------------------------------------------- */
uint64_t hal_time_us(void) { return h.now_us; }

bool hal_can_recv(rig_rx_t *rx)
{
    if (h.can_rx_n == 0u) {
        return false;
    }
    *rx = h.can_rx[h.can_rx_head];
    h.can_rx_head = (h.can_rx_head + 1u) % HAL_SCRIPT_FRAMES;
    h.can_rx_n--;
    return true;
}

bool hal_can_send(const rig_frame_t *frame)
{
    if (h.refuse_can || h.can_tx_n == HAL_SCRIPT_FRAMES) {
        return false;
    }
    h.can_tx[h.can_tx_n++] = *frame;
    return true;
}

size_t hal_serial_recv(uint8_t *buf, size_t cap)
{
    size_t k = 0;
    for (; k < cap && h.ser_rx_n > 0u; k++, h.ser_rx_n--) {
        buf[k] = h.ser_rx[h.ser_rx_head];
        h.ser_rx_head = (h.ser_rx_head + 1u) % HAL_SCRIPT_BYTES;
    }
    return k;
}

size_t hal_serial_send(const uint8_t *buf, size_t n)
{
    size_t k = 0;
    for (; k < n && k < h.serial_limit && h.ser_tx_n < HAL_SCRIPT_BYTES; k++) {
        h.ser_tx[h.ser_tx_n++] = buf[k];
    }
    return k;
}

void hal_pwm_set(int wire, uint16_t duty_e4) { h.pwm[wire & 1] = duty_e4; }
void hal_relay_set(bool open) { h.relay_open = open; }
int32_t hal_encoder_counts(void) { return h.counts; }

bool hal_temperature_mK(int wire, int32_t *mK)
{
    *mK = h.temp_mK[wire & 1];
    return h.temp_valid[wire & 1];
}
