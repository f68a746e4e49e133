"""The rig firmware kit (rig_firmware/) compiled into a Python extension with cffi in API
mode: the C compiler checks these declarations against the real headers, so a wrong one
is a compile error, never a silent misread (cffi's ABI mode would read a misdeclared
structure wrongly).  Built once per test session into a temporary directory.

``build(tmp_factory)`` gives ``(ffi, lib)`` for the sources as the firmware compiles them;
``build(tmp_factory, mutants=True)`` the same sources with ``-DRIG_MUTATION_TESTING``, where
``lib.rig_mutant`` removes one rule (rig_firmware/src/rig_rules.h).

The cantools functions and structures are declared from the generated header itself
(comments stripped, declarations taken as they are): nothing here retypes the DBC.
"""
from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FW = ROOT / "rig_firmware"
SOURCES = ("src/rig_core.c", "src/e2e.c", "src/serial_frame.c", "src/rig_main.c",
           "generated/sma_rig.c", "generated/sma_rig_protocol.c", "host/hal_script.c")
INCLUDES = ("include", "src", "generated", "host")
CFLAGS = ["-std=c11", "-O2", "-Wall", "-Wno-unused-function"]

CDEF = """
typedef struct { uint32_t id; uint8_t len; bool extended; uint8_t data[8]; } rig_frame_t;
typedef struct { rig_frame_t frame; uint64_t t_us; } rig_rx_t;

uint8_t e2e_crc8h2f(const uint8_t *data, size_t n);
uint8_t e2e_p02_crc(const uint8_t *frame, size_t len, uint8_t data_id);
typedef struct { uint8_t data_id; uint8_t counter; } e2e_sender_t;
void e2e_sender_init(e2e_sender_t *tx, uint8_t data_id);
void e2e_protect(e2e_sender_t *tx, uint8_t *frame, size_t len);
typedef enum { E2E_OK, E2E_WRONG_LENGTH, E2E_CRC, E2E_REPEATED, E2E_SKIPPED, E2E_RANGE, ... }
    e2e_status_t;
typedef struct { uint32_t ok, lost, wrong_length, crc, repeated, skipped, range; } e2e_counts_t;
typedef bool (*e2e_range_fn)(const uint8_t *frame);
typedef struct { uint8_t data_id; uint8_t length; uint8_t tolerance; int8_t last_counter;
                 e2e_range_fn in_range; e2e_counts_t counts; ...; } e2e_receiver_t;
void e2e_receiver_init(e2e_receiver_t *rx, uint8_t data_id, uint8_t length,
                       uint8_t tolerance, e2e_range_fn in_range);
e2e_status_t e2e_check(e2e_receiver_t *rx, const uint8_t *frame, size_t len);

uint16_t serial_crc16(const uint8_t *data, size_t n);
size_t cobs_encode(const uint8_t *in, size_t n, uint8_t *out);
int cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap);
size_t serial_encode_frame(const rig_frame_t *f, uint8_t out[]);
bool serial_decode_packet(const uint8_t *packet, size_t n, rig_frame_t *f);
typedef struct { uint32_t frames, bad_frames, overlong, dropped_bytes; } serial_counts_t;
typedef enum { DEFRAME_NONE, DEFRAME_FRAME, DEFRAME_BAD, DEFRAME_OVERLONG, ... }
    deframe_result_t;
typedef struct { serial_counts_t counts; ...; } serial_deframer_t;
void serial_deframer_init(serial_deframer_t *d);
deframe_result_t serial_deframer_push(serial_deframer_t *d, uint8_t byte, rig_frame_t *out);
#define SERIAL_MAX_WIRE ...

typedef struct {
    uint32_t period_us, status_every;
    int64_t command_timeout_us, ctrl_status_timeout_us, max_command_age_us;
    uint32_t counter_tolerance;
    int32_t temp_limit_mK;
    int64_t angle_raw_per_count_q32;
    int32_t count_limit;
    float rad_per_count, rate_per_count_nominal, rate_c1, rate_c2, rate_tau_s;
    ...;
} rig_config_t;
typedef struct {
    const rig_rx_t *frames; size_t n_frames; int32_t encoder_counts;
    int32_t temp_mK[2]; bool temp_valid[2]; uint64_t judge_us; ...;
} rig_inputs_t;
typedef struct {
    rig_frame_t frames[2]; size_t n_frames; uint16_t duty[2]; bool relay_open; ...;
} rig_outputs_t;
typedef struct {
    uint32_t frames_received, frames_rejected, e2e_errors, own_echoes, unknown_id, ignored;
    uint32_t commands_applied, timeouts, rejected_cmds, stale_commands;
    uint32_t heater_on_while_not_armed; ...;
} rig_counts_t;
typedef struct {
    rig_config_t cfg; uint8_t state, fault, first_fault; bool relay_open; uint16_t duty[2];
    uint8_t seq; uint32_t ticks; float rate; e2e_receiver_t rx_command, rx_ctrl_status;
    rig_counts_t counts; ...;
} rig_state_t;
void rig_init(rig_state_t *s, const rig_config_t *cfg);
void rig_step(rig_state_t *s, uint64_t now_us, const rig_inputs_t *in, rig_outputs_t *out);
void rig_receive(rig_state_t *s, const rig_rx_t *rx);

typedef struct { uint32_t send_errors, rx_overflow, iterations; ...; } rig_app_counts_t;
typedef struct { rig_state_t core; serial_deframer_t deframer; rig_outputs_t out;
                 rig_app_counts_t counts; ...; } rig_app_t;
#define RIG_LINK_CAN ...
#define RIG_LINK_SERIAL ...
void rig_app_init(rig_app_t *app, const rig_config_t *cfg, unsigned links);
void rig_main_iteration(rig_app_t *app);
void rig_main_receive(rig_app_t *app);

void hal_script_reset(void);
void hal_script_set_time(uint64_t t_us);
void hal_script_set_sensors(int32_t counts, int32_t temp_pos_mK, bool pos_valid,
                            int32_t temp_neg_mK, bool neg_valid);
bool hal_script_push_can(const rig_rx_t *rx);
size_t hal_script_push_serial(const uint8_t *bytes, size_t n);
void hal_script_refuse_sends(bool can, size_t serial_limit);
size_t hal_script_pop_can(rig_frame_t *out, size_t cap);
size_t hal_script_pop_serial(uint8_t *out, size_t cap);
uint16_t hal_script_pwm(int wire);
bool hal_script_relay_open(void);

bool sma_rig_heater_command_in_range(const uint8_t *data);
bool sma_rig_controller_status_in_range(const uint8_t *data);
typedef struct { uint16_t id; uint8_t length; uint8_t data_id; } sma_rig_proto_message_t;
extern const sma_rig_proto_message_t sma_rig_proto_messages[];
#define SMA_RIG_PROTO_MESSAGE_COUNT ...
"""
MUTANT_CDEF = """
extern int rig_mutant;
extern const char *const rig_rule_names[];
#define RIG_RULE_COUNT ...
"""

_built: dict[bool, tuple] = {}


def gen():
    """rig_firmware/gen.py as a module (it is a script, not part of a package)."""
    if "rig_firmware_gen" not in sys.modules:
        spec = importlib.util.spec_from_file_location("rig_firmware_gen", FW / "gen.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules["rig_firmware_gen"] = module
        spec.loader.exec_module(module)
    return sys.modules["rig_firmware_gen"]


def cantools_cdef(header: str) -> str:
    """The structures and function declarations of the cantools header, as written."""
    text = re.sub(r"/\*.*?\*/", "", header, flags=re.S)
    structs = re.findall(r"^struct sma_rig_\w+_t \{.*?^\};", text, flags=re.S | re.M)
    funcs = re.findall(r"^(?:int|bool|double|u?int\d+_t) sma_rig_\w+\([^;]*\);", text,
                       flags=re.M)
    return "\n".join(structs + funcs)


def build(tmp_factory, mutants: bool = False):
    """``(ffi, lib)``, compiled on first use in this session (raises when it does not)."""
    if mutants not in _built:
        import cffi
        ffi = cffi.FFI()
        ffi.cdef(CDEF + cantools_cdef((FW / "generated" / "sma_rig.h").read_text())
                 + (MUTANT_CDEF if mutants else ""))
        name = "_rigfw_mutants" if mutants else "_rigfw"
        ffi.set_source(
            name, '#include "rig_main.h"\n#include "sma_rig.h"\n#include "sma_rig_protocol.h"\n'
            '#include "hal_script.h"\n' + ('#include "rig_rules.h"\n' if mutants else ""),
            sources=[str(FW / s) for s in SOURCES],
            include_dirs=[str(FW / i) for i in INCLUDES],
            extra_compile_args=CFLAGS, libraries=["m"],
            define_macros=[("RIG_MUTATION_TESTING", "1")] if mutants else [])
        out = tmp_factory.mktemp(name)
        path = ffi.compile(tmpdir=str(out), verbose=False)
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        sys.modules[name] = module
        _built[mutants] = (module.ffi, module.lib)
    return _built[mutants]
