/* The serial wire format, exactly as drivers/transports/cobs.py (the sma_serial bus) frames it:
 *
 *     COBS( id_lo id_hi | len | data[len] | crc_lo crc_hi )  0x00
 *
 * id: u16 LE, 11 bits (bits 11..15 zero); len 0..8; crc: CRC-16/IBM-3740 (poly 0x1021,
 * init 0xFFFF, no reflection, no xor-out; check value 0x29B1) over id, len and data.
 * A receiver drops bad packets and, after more than 14 bytes without a 0x00, everything up
 * to the next 0x00; empty packets are ignored (docs/protocol.md, "Serial wire format"). */
#ifndef SERIAL_FRAME_H
#define SERIAL_FRAME_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_frame.h"

#define SERIAL_MAX_RAW (2u + 1u + RIG_FRAME_MAX_DATA + 2u)     /* 13 */
#define SERIAL_MAX_ENCODED (SERIAL_MAX_RAW + 1u)                /* 14: COBS adds one */
#define SERIAL_MAX_WIRE (SERIAL_MAX_ENCODED + 1u)               /* 15: and the delimiter */

uint16_t serial_crc16(const uint8_t *data, size_t n);

/* Canonical COBS (no delimiter appended); `out` holds n + n / 254 + 1 bytes. */
size_t cobs_encode(const uint8_t *in, size_t n, uint8_t *out);
/* The decoded length, or -1 if `in` is not valid COBS or does not fit in `cap`. */
int cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap);

/* The wire bytes of one frame, delimiter included; 0 for a frame serial cannot carry
 * (extended, id > 0x7FF, len > 8). */
size_t serial_encode_frame(const rig_frame_t *f, uint8_t out[SERIAL_MAX_WIRE]);
/* One packet without its delimiter; false if it is not a valid frame. */
bool serial_decode_packet(const uint8_t *packet, size_t n, rig_frame_t *f);

typedef struct {
    uint32_t frames, bad_frames, overlong, dropped_bytes;
} serial_counts_t;

typedef enum {
    DEFRAME_NONE = 0,          /* nothing yet */
    DEFRAME_FRAME,             /* *out holds a frame */
    DEFRAME_BAD,               /* a packet that failed COBS, length or CRC: dropped */
    DEFRAME_OVERLONG,          /* more than 14 bytes without a delimiter: dropping to the next */
} deframe_result_t;

typedef struct {
    uint8_t buf[SERIAL_MAX_ENCODED];
    uint8_t n;
    bool skipping;
    serial_counts_t counts;
} serial_deframer_t;

void serial_deframer_init(serial_deframer_t *d);
/* One received byte. */
deframe_result_t serial_deframer_push(serial_deframer_t *d, uint8_t byte, rig_frame_t *out);

#endif
