/* E2E profile 2 protection and checks (e2e.h). */
#include "e2e.h"

#include "rig_rules.h"

static uint8_t crc8h2f_step(uint8_t crc, uint8_t byte)
{
    crc ^= byte;
    for (int i = 0; i < 8; i++) {
        crc = (crc & 0x80u) ? (uint8_t)((crc << 1) ^ 0x2Fu) : (uint8_t)(crc << 1);
    }
    return crc;
}

uint8_t e2e_crc8h2f(const uint8_t *data, size_t n)
{
    uint8_t crc = 0xFFu;
    for (size_t i = 0; i < n; i++) {
        crc = crc8h2f_step(crc, data[i]);
    }
    return crc ^ 0xFFu;
}

uint8_t e2e_p02_crc(const uint8_t *frame, size_t len, uint8_t data_id)
{
    uint8_t crc = 0xFFu;
    for (size_t i = 1; i < len; i++) {
        crc = crc8h2f_step(crc, frame[i]);
    }
    return crc8h2f_step(crc, data_id) ^ 0xFFu;
}

void e2e_sender_init(e2e_sender_t *tx, uint8_t data_id)
{
    tx->data_id = data_id;
    tx->counter = 0;
}

void e2e_protect(e2e_sender_t *tx, uint8_t *frame, size_t len)
{
    frame[1] = (uint8_t)((frame[1] & 0xF0u) | tx->counter);
    frame[0] = e2e_p02_crc(frame, len, tx->data_id);
    tx->counter = (uint8_t)((tx->counter + 1u) & 0x0Fu);
}

void e2e_receiver_init(e2e_receiver_t *rx, uint8_t data_id, uint8_t length,
                       uint8_t tolerance, e2e_range_fn in_range)
{
    const e2e_counts_t zero = {0};
    rx->data_id = data_id;
    rx->length = length;
    rx->tolerance = tolerance > E2E_COUNTER_MODULO - 2u ? E2E_COUNTER_MODULO - 2u : tolerance;
    rx->in_range = in_range;
    rx->counts = zero;
    e2e_receiver_reset(rx);
}

void e2e_receiver_reset(e2e_receiver_t *rx)
{
    rx->last_counter = -1;
}

e2e_status_t e2e_check(e2e_receiver_t *rx, const uint8_t *frame, size_t len)
{
    e2e_counts_t *c = &rx->counts;
    if (len != rx->length && (RULE(E2E_LENGTH) || len > 8u || len < 2u)) {
        c->wrong_length++;
        return E2E_WRONG_LENGTH;
    }
    if (RULE(E2E_CRC) && e2e_p02_crc(frame, len, rx->data_id) != frame[0]) {
        c->crc++;
        return E2E_CRC;
    }
    uint8_t counter = frame[1] & 0x0Fu;
    if (rx->last_counter >= 0 && counter != ((rx->last_counter + 1) & 0x0F)) {
        uint8_t delta = (uint8_t)((counter - rx->last_counter) & 0x0F);
        if (delta == 0u && RULE(E2E_REPEATED)) {
            c->repeated++;
            return E2E_REPEATED;
        }
        if (delta != 0u && delta - 1u > rx->tolerance && RULE(E2E_SKIPPED)) {
            if (RULE(E2E_RESYNC)) {
                rx->last_counter = (int8_t)counter;
            }
            c->skipped++;
            return E2E_SKIPPED;
        }
        if (delta != 0u) {
            c->lost += delta - 1u;
        }
    }
    rx->last_counter = (int8_t)counter;
    if (RULE(E2E_RANGE) && !rx->in_range(frame)) {
        c->range++;
        return E2E_RANGE;
    }
    c->ok++;
    return E2E_OK;
}
