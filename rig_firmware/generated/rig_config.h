/* Generated from bench_configs/physical_can0.toml by python rig_firmware/gen.py --bench bench_configs/physical_can0.toml: do not edit.
 * What each value is: docs/firmware.md, "Configuration". */
#ifndef RIG_CONFIG_H
#define RIG_CONFIG_H

#define RIG_CFG_PERIOD_US (1000u)
#define RIG_CFG_STATUS_EVERY (10u)
#define RIG_CFG_COMMAND_TIMEOUT_US (20000LL)
#define RIG_CFG_CTRL_STATUS_TIMEOUT_US (50000LL)
#define RIG_CFG_MAX_COMMAND_AGE_US (5000LL)
#define RIG_CFG_COUNTER_TOLERANCE (1u)
#define RIG_CFG_TEMP_LIMIT_MK (120000)
#define RIG_CFG_ANGLE_RAW_PER_COUNT_Q32 (4117748322913LL)
#define RIG_CFG_COUNT_LIMIT (6260)
#define RIG_CFG_RAD_PER_COUNT (9.587379924285257e-05f)
#define RIG_CFG_RATE_PER_COUNT_NOMINAL (0.09587379924285257f)
#define RIG_CFG_RATE_C1 (0.34662578610210465f)
#define RIG_CFG_RATE_C2 (0.6533742138978953f)
#define RIG_CFG_RATE_TAU_S (0.0005305164769729845f)

/* rig_config_t's initializer (rig_core.h) */
#define RIG_CONFIG_INIT { \
    RIG_CFG_PERIOD_US, \
    RIG_CFG_STATUS_EVERY, \
    RIG_CFG_COMMAND_TIMEOUT_US, \
    RIG_CFG_CTRL_STATUS_TIMEOUT_US, \
    RIG_CFG_MAX_COMMAND_AGE_US, \
    RIG_CFG_COUNTER_TOLERANCE, \
    RIG_CFG_TEMP_LIMIT_MK, \
    RIG_CFG_ANGLE_RAW_PER_COUNT_Q32, \
    RIG_CFG_COUNT_LIMIT, \
    RIG_CFG_RAD_PER_COUNT, \
    RIG_CFG_RATE_PER_COUNT_NOMINAL, \
    RIG_CFG_RATE_C1, \
    RIG_CFG_RATE_C2, \
    RIG_CFG_RATE_TAU_S, \
}

/* the link to the controller: bench bus.interface = "socketcan" */
#define RIG_CFG_LINKS (RIG_LINK_CAN)
#define RIG_CFG_CAN_BITRATE (1000000u)
#define RIG_CFG_SERIAL_BAUD (1000000u)
/* plant.ambient_K: the thermistors read absolute temperature, the rig reports it above ambient */
#define RIG_CFG_AMBIENT_K (273.0f)

#endif
