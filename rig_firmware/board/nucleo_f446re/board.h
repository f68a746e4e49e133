/* The NUCLEO-F446RE port's own entry points (the rest of it is hal.h). */
#ifndef BOARD_H
#define BOARD_H

void board_init(void);          /* clock, pins, peripherals, the tick, the watchdog */
void board_wait_tick(void);     /* sleep until the next period; feeds the watchdog */
void board_safe_outputs(void);  /* heaters off, relay open: for the fault handlers */

#endif
