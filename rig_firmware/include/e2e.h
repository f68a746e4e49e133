/* End-to-end protection: AUTOSAR E2E profile 2 layout, CRC-8H2F and the alive counter,
 * as drivers/protocol/e2e.py and docs/protocol.md ("End-to-end protection") define them.
 *
 * byte 0: CRC-8H2F (poly 0x2F, init 0xFF, xor-out 0xFF) over bytes 1..len-1 and then the
 * message's DataID; byte 1 bits 0..3: the counter, +1 per frame, 15 wraps to 0.
 * A receiver accepts a frame after, in this order: length, CRC, counter (0 = a repeat;
 * up to `tolerance` lost frames accepted; a larger jump rejected, and the receiver
 * re-synchronises on it), every value in its DBC range.  Every rejection counts once. */
#ifndef E2E_H
#define E2E_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define E2E_COUNTER_MODULO 16u

uint8_t e2e_crc8h2f(const uint8_t *data, size_t n);     /* check value 0xDF for "123456789" */
uint8_t e2e_p02_crc(const uint8_t *frame, size_t len, uint8_t data_id);

typedef struct {
    uint8_t data_id;
    uint8_t counter;                   /* the next frame's */
} e2e_sender_t;

void e2e_sender_init(e2e_sender_t *tx, uint8_t data_id);
/* Fill the counter (byte 1, bits 0..3; bits 4..7 are the payload's) and the CRC. */
void e2e_protect(e2e_sender_t *tx, uint8_t *frame, size_t len);

typedef enum {
    E2E_OK = 0,
    E2E_WRONG_LENGTH,
    E2E_CRC,
    E2E_REPEATED,
    E2E_SKIPPED,
    E2E_RANGE,
} e2e_status_t;

typedef struct {
    uint32_t ok, lost, wrong_length, crc, repeated, skipped, range;
} e2e_counts_t;

/* every value of a frame of the right length within its range (generated per message) */
typedef bool (*e2e_range_fn)(const uint8_t *frame);

typedef struct {
    uint8_t data_id;
    uint8_t length;
    uint8_t tolerance;                 /* lost frames accepted between two: 0..14 */
    int8_t last_counter;               /* -1: none yet, the next frame sets the reference */
    e2e_range_fn in_range;
    e2e_counts_t counts;
} e2e_receiver_t;

void e2e_receiver_init(e2e_receiver_t *rx, uint8_t data_id, uint8_t length,
                       uint8_t tolerance, e2e_range_fn in_range);
void e2e_receiver_reset(e2e_receiver_t *rx);   /* forget the counter history */
e2e_status_t e2e_check(e2e_receiver_t *rx, const uint8_t *frame, size_t len);

#endif
