/* The rig's main loop body above the HAL: rig_main_iteration() once per period, on a
 * board (from its tick) or in a host process (after its own wait): it drains what arrived
 * (CAN frames, serial bytes through the deframer), reads the encoder and the
 * temperatures, runs rig_step(), sets the outputs (heaters off first, then the relay) and
 * sends the frames on every enabled link.  Between iterations, rig_main_receive() as soon
 * as something arrived: the frames handled at once (rig_receive) and the outputs set, so
 * a HeaterCommand drives the heaters the moment it arrives, not up to a period later. */
#ifndef RIG_MAIN_H
#define RIG_MAIN_H

#include <stdint.h>

#include "rig_core.h"
#include "serial_frame.h"

#define RIG_LINK_CAN 1u
#define RIG_LINK_SERIAL 2u
#define RIG_MAX_RX 16u                 /* frames taken per iteration; more wait for the next */

typedef struct {
    uint32_t send_errors;              /* frames a link refused (or took only in part) */
    uint32_t rx_overflow;              /* serial frames beyond RIG_MAX_RX in one iteration */
    uint32_t iterations;
} rig_app_counts_t;

typedef struct {
    rig_state_t core;
    serial_deframer_t deframer;
    unsigned links;                    /* RIG_LINK_CAN | RIG_LINK_SERIAL */
    bool serial_sync;                  /* the next serial frame starts with a 0x00 */
    rig_rx_t rx[RIG_MAX_RX];
    rig_outputs_t out;
    rig_app_counts_t counts;
} rig_app_t;

void rig_app_init(rig_app_t *app, const rig_config_t *cfg, unsigned links);
void rig_main_iteration(rig_app_t *app);
void rig_main_receive(rig_app_t *app);

#endif
