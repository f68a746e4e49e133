/* A scripted HAL for host tests: the test sets the time and the sensors, queues received
 * CAN frames and serial bytes, and reads back what the firmware sent and drove.  Not a
 * host port (that one talks to real links); the tests and the sanitizer run use it. */
#ifndef HAL_SCRIPT_H
#define HAL_SCRIPT_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rig_frame.h"

#define HAL_SCRIPT_FRAMES 64u
#define HAL_SCRIPT_BYTES 4096u

void hal_script_reset(void);
void hal_script_set_time(uint64_t t_us);
void hal_script_set_sensors(int32_t counts, int32_t temp_pos_mK, bool pos_valid,
                            int32_t temp_neg_mK, bool neg_valid);
bool hal_script_push_can(const rig_rx_t *rx);              /* false: queue full */
size_t hal_script_push_serial(const uint8_t *bytes, size_t n);
void hal_script_refuse_sends(bool can, size_t serial_limit); /* serial: bytes taken per call */
size_t hal_script_pop_can(rig_frame_t *out, size_t cap);   /* the frames sent, oldest first */
size_t hal_script_pop_serial(uint8_t *out, size_t cap);
uint16_t hal_script_pwm(int wire);
bool hal_script_relay_open(void);

#endif
