/* A CAN frame as the rig firmware handles it, on CAN or on the serial link. */
#ifndef RIG_FRAME_H
#define RIG_FRAME_H

#include <stdbool.h>
#include <stdint.h>

#define RIG_FRAME_MAX_DATA 8u

typedef struct {
    uint32_t id;                       /* 11-bit (or, received, 29-bit when extended) */
    uint8_t len;                       /* data bytes; a received len > 8 is a wrong length */
    bool extended;
    uint8_t data[RIG_FRAME_MAX_DATA];
} rig_frame_t;

/* A received frame and when it arrived [µs, the HAL's clock]: a command's age and the
 * command timeout run from its arrival, not from the tick that handles it. */
typedef struct {
    rig_frame_t frame;
    uint64_t t_us;
} rig_rx_t;

#endif
