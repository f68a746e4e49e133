/* The pin link: the rig firmware's pins between the host port (rig_posix) and the
 * simulated hardware, a process of its own (sma-hil's plant process, hil/sil/plant_proc.py).
 *
 * One AF_UNIX SOCK_SEQPACKET connection; every record has a fixed size, little-endian.
 * Once per iteration, when the firmware reads its encoder, the port sends a SAMPLE and
 * waits for the READING: the request carries what the pins drive (both duties and the
 * relay, and when they were set), the reply what they read (the encoder's counts and both
 * thermistors) at the request's instant.  Every time is the firmware's own clock
 * (hal_time_us(), µs), so the plant is advanced to each exchange's stamp and no clock of
 * the plant process is involved.  A SAMPLE also carries what the test bench reads of the
 * rig (its state and counters, the round trips it measured), as a board's debug port would;
 * nothing of it reaches the plant model.  BYE is the last record: heaters off, then the
 * port closes the link.
 *
 * request (port -> plant), PIN_REQUEST_SIZE bytes:
 *   0   u8   magic 0x50          1   u8   version 1      2   u8   kind (SAMPLE 1, BYE 2)
 *   3   u8   flags: bit 0 the relay is open
 *   4   u32  exchange number, from 1
 *   8   u64  t_sample_us   the instant of this sample
 *   16  u64  t_set_us      when the duties and relay below were set (0: not yet)
 *   24  u64  start_us      arrival of the first command the firmware applied (0: none yet):
 *                          the bench's scenario time starts there, as on the Python rig
 *   32  u64  last_cmd_us   arrival of the last applied command (0: none)
 *   40  u64  last_status_us  arrival of the last valid ControllerStatus (0: none)
 *   48  u16  duty_pos_e4   50  u16  duty_neg_e4 (0..10000 = 0..100 %)
 *   52  u8   state, 53 u8 fault, 54 u8 first_fault (RigStatus' values), 55 u8 n_latency
 *   56  u32  latency_us[PIN_LATENCY_MAX]  report sent -> its command received, measured
 *                          since the previous request
 *   88  u32  lateness_us   how late the last iteration woke after its deadline
 *   92  u32  counters[PIN_COUNTER_COUNT]  in PIN_COUNTERS' order, as of the request
 * reply (plant -> port), PIN_REPLY_SIZE bytes:
 *   0   u8   magic 0x50          1   u8   version 1      2   u8   kind (READING 1)
 *   3   u8   flags: bit 0 the positive thermistor reads, bit 1 the negative one, bit 2 the
 *             encoder reports (clear: the bench's sensor_dropout fault)
 *   4   u32  the request's exchange number
 *   8   i32  encoder counts    12  i32  temp_pos_mK    16  i32  temp_neg_mK (above ambient)
 *   20  u32  zero
 */
#ifndef PIN_LINK_H
#define PIN_LINK_H

#include <stdint.h>

#define PIN_MAGIC 0x50u
#define PIN_VERSION 1u
#define PIN_SAMPLE 1u
#define PIN_BYE 2u
#define PIN_READING 1u
#define PIN_FLAG_RELAY_OPEN 0x01u
#define PIN_FLAG_POS_VALID 0x01u
#define PIN_FLAG_NEG_VALID 0x02u
#define PIN_FLAG_ENCODER 0x04u
#define PIN_LATENCY_MAX 8u

/* the counters a request carries, in order (the Python side: hil/sil/pin_link.py) */
#define PIN_COUNTERS(X) \
    X(frames_received) X(frames_rejected) X(e2e_errors) X(own_echoes) X(unknown_id) \
    X(ignored) X(commands_applied) X(timeouts) X(rejected_cmds) X(stale_commands) \
    X(heater_on_while_not_armed) X(rx_ok) X(rx_lost) X(rx_wrong_length) X(rx_crc) \
    X(rx_repeated) X(rx_skipped) X(rx_range) X(frames_sent) X(send_errors) X(rx_overflow) \
    X(iterations) X(overruns) X(skipped_periods) X(ring_overflow) X(link_tx_dropped) \
    X(link_rx_malformed) X(link_peers) X(latency_dropped) X(reports_dropped)

#define PIN_COUNTER_ID(name) PIN_C_##name,
enum { PIN_COUNTERS(PIN_COUNTER_ID) PIN_COUNTER_COUNT };
#undef PIN_COUNTER_ID

#define PIN_REQUEST_SIZE (92u + 4u * PIN_COUNTER_COUNT)
#define PIN_REPLY_SIZE 24u

#endif
