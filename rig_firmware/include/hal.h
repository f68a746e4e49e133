/* The hardware abstraction the rig firmware runs on: implement these for a board (or a
 * host process) and rig_main_iteration() (rig_main.h) runs the rig on it.  Nothing above
 * this line knows the chip; board/nucleo_f446re/board.c is one implementation.
 *
 * Every function returns at once (none blocks for I/O): the main iteration runs once per
 * period and must finish well inside it.  The functions are called from the main
 * iteration only, never from an interrupt. */
#ifndef HAL_H
#define HAL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_frame.h"

/* Monotonic time in µs since an arbitrary origin (never 0 after start-up: 0 means
 * "not given" in rig_inputs_t.judge_us), 64 bits so that it never wraps. */
uint64_t hal_time_us(void);

/* CAN: the oldest received frame and its arrival time (hal_time_us's clock); false when
 * none is waiting.  Remote frames arrive with len 0. */
bool hal_can_recv(rig_rx_t *rx);
/* Queue one frame; false when it cannot be sent now (counted, not retried: the peer's
 * timeouts are the backstop). */
bool hal_can_send(const rig_frame_t *frame);

/* Serial link: up to `cap` received bytes, 0 when none. */
size_t hal_serial_recv(uint8_t *buf, size_t cap);
/* Queue bytes; returns how many were taken (fewer: the rest is dropped, and the next frame
 * starts with a 0x00 that ends the partial one at the receiver). */
size_t hal_serial_send(const uint8_t *buf, size_t n);

/* Heater PWM of one wire (RIG_WIRE_POS, RIG_WIRE_NEG), 0..10000 = 0..100 %. */
void hal_pwm_set(int wire, uint16_t duty_e4);
/* The main relay: open = no power reaches either wire whatever the PWM does. */
void hal_relay_set(bool open);
/* The encoder's position in counts from the angle zero (2 pi = counts_per_rev). */
int32_t hal_encoder_counts(void);
/* A wire's temperature above ambient in mK; false when there is no valid reading (an
 * open or shorted thermistor): the rig reports it invalid and latches OVERTEMP, since it
 * cannot protect a wire it cannot measure.  A rig without thermistors returns a valid
 * reading here on purpose, and is protected by the controller's thermal observer alone. */
bool hal_temperature_mK(int wire, int32_t *mK);

#endif
