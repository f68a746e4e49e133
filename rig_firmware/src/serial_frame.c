/* COBS + CRC-16 framing of CAN frames on a serial link (serial_frame.h). */
#include "serial_frame.h"

#include <string.h>

uint16_t serial_crc16(const uint8_t *data, size_t n)
{
    uint16_t crc = 0xFFFFu;
    for (size_t i = 0; i < n; i++) {
        crc ^= (uint16_t)(data[i] << 8);
        for (int b = 0; b < 8; b++) {
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
        }
    }
    return crc;
}

size_t cobs_encode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t code_at = 0, o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0u) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
            continue;
        }
        out[o++] = in[i];
        if (++code == 0xFFu) {           /* a full block of 254: no zero implied */
            out[code_at] = code;
            if (i + 1u == n) {
                return o;                /* at the very end: no further block */
            }
            code_at = o++;
            code = 1;
        }
    }
    out[code_at] = code;
    return o;
}

int cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap)
{
    size_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = in[i];
        if (code == 0u || i + code > n) {
            return -1;                   /* a code 0x00, or a block past the end */
        }
        size_t end = i + code;
        for (i++; i < end; i++) {
            if (o >= cap) {
                return -1;
            }
            out[o++] = in[i];
        }
        if (code != 0xFFu && i < n) {
            if (o >= cap) {
                return -1;
            }
            out[o++] = 0u;
        }
    }
    return (int)o;
}

size_t serial_encode_frame(const rig_frame_t *f, uint8_t out[SERIAL_MAX_WIRE])
{
    uint8_t raw[SERIAL_MAX_RAW];
    if (f->extended || f->id > 0x7FFu || f->len > RIG_FRAME_MAX_DATA) {
        return 0;
    }
    raw[0] = (uint8_t)(f->id & 0xFFu);
    raw[1] = (uint8_t)(f->id >> 8);
    raw[2] = f->len;
    memcpy(&raw[3], f->data, f->len);
    uint16_t crc = serial_crc16(raw, 3u + f->len);
    raw[3u + f->len] = (uint8_t)(crc & 0xFFu);
    raw[4u + f->len] = (uint8_t)(crc >> 8);
    size_t k = cobs_encode(raw, 5u + f->len, out);
    out[k] = 0u;
    return k + 1u;
}

bool serial_decode_packet(const uint8_t *packet, size_t n, rig_frame_t *f)
{
    uint8_t raw[SERIAL_MAX_RAW];
    if (n > SERIAL_MAX_ENCODED) {
        return false;
    }
    int k = cobs_decode(packet, n, raw, sizeof raw);
    if (k < 5) {
        return false;
    }
    uint8_t len = raw[2];
    if (len > RIG_FRAME_MAX_DATA || (size_t)k != 5u + len) {
        return false;
    }
    uint16_t crc = serial_crc16(raw, (size_t)k - 2u);
    if (crc != (uint16_t)(raw[k - 2] | (raw[k - 1] << 8)) || (raw[1] & 0xF8u)) {
        return false;
    }
    f->id = (uint32_t)(raw[0] | (raw[1] << 8));
    f->len = len;
    f->extended = false;
    memset(f->data, 0, sizeof f->data);
    memcpy(f->data, &raw[3], len);
    return true;
}

void serial_deframer_init(serial_deframer_t *d)
{
    memset(d, 0, sizeof *d);
}

deframe_result_t serial_deframer_push(serial_deframer_t *d, uint8_t byte, rig_frame_t *out)
{
    if (byte != 0u) {
        if (d->n < SERIAL_MAX_ENCODED) {
            d->buf[d->n++] = byte;
            return DEFRAME_NONE;
        }
        d->counts.dropped_bytes += d->n + 1u;     /* the 15th byte without a delimiter */
        d->n = 0;
        if (d->skipping) {
            return DEFRAME_NONE;                  /* one error per run, however long */
        }
        d->skipping = true;
        d->counts.overlong++;
        return DEFRAME_OVERLONG;
    }
    uint8_t n = d->n;
    d->n = 0;
    if (d->skipping) {                            /* the tail of an overlong run */
        d->skipping = false;
        d->counts.dropped_bytes += n;
        return DEFRAME_NONE;
    }
    if (n == 0u) {
        return DEFRAME_NONE;                      /* an empty packet: a sender's sync */
    }
    if (!serial_decode_packet(d->buf, n, out)) {
        d->counts.bad_frames++;
        d->counts.dropped_bytes += n;
        return DEFRAME_BAD;
    }
    d->counts.frames++;
    return DEFRAME_FRAME;
}
