/* The NUCLEO-F446RE port's own entry points (the rest of it is hal.h). */
#ifndef BOARD_H
#define BOARD_H

void board_init(void);          /* clock, pins, peripherals, the tick, the watchdog */
#include <stdbool.h>

/* sleep until something happens: true when the next period has come (and the watchdog is
 * fed), false when a frame or a serial byte came in first */
bool board_wait_event(void);
void board_safe_outputs(void);  /* heaters off, relay open: for the fault handlers */

#endif
