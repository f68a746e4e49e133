/* Generated from drivers/sma_rig.dbc by python rig_firmware/gen.py: do not edit.
 * tests/test_fw_generated.py fails when this file and the DBC disagree. */
#ifndef SMA_RIG_PROTOCOL_H
#define SMA_RIG_PROTOCOL_H

#include <stdbool.h>
#include <stdint.h>

/* EncoderReport: Rig -> Controller */
#define SMA_RIG_PROTO_ENCODER_REPORT_ID (0x110u)
#define SMA_RIG_PROTO_ENCODER_REPORT_LENGTH (8u)
#define SMA_RIG_PROTO_ENCODER_REPORT_DATA_ID (0x1au)
#define SMA_RIG_PROTO_ENCODER_REPORT_SEQ_RAW_MIN (0)
#define SMA_RIG_PROTO_ENCODER_REPORT_SEQ_RAW_MAX (255)
#define SMA_RIG_PROTO_ENCODER_REPORT_SEQ_SCALE (1.0f)
#define SMA_RIG_PROTO_ENCODER_REPORT_ANGLE_RAW_MIN (-6000000)
#define SMA_RIG_PROTO_ENCODER_REPORT_ANGLE_RAW_MAX (6000000)
#define SMA_RIG_PROTO_ENCODER_REPORT_ANGLE_SCALE (1e-07f)
#define SMA_RIG_PROTO_ENCODER_REPORT_RATE_RAW_MIN (-30000)
#define SMA_RIG_PROTO_ENCODER_REPORT_RATE_RAW_MAX (30000)
#define SMA_RIG_PROTO_ENCODER_REPORT_RATE_SCALE (0.02f)

/* HeaterCommand: Controller -> Rig */
#define SMA_RIG_PROTO_HEATER_COMMAND_ID (0x120u)
#define SMA_RIG_PROTO_HEATER_COMMAND_LENGTH (8u)
#define SMA_RIG_PROTO_HEATER_COMMAND_DATA_ID (0x2bu)
/* every signal of a HeaterCommand frame (8 bytes) within its DBC range */
bool sma_rig_heater_command_in_range(const uint8_t *data);

/* RigStatus: Rig -> Controller */
#define SMA_RIG_PROTO_RIG_STATUS_ID (0x140u)
#define SMA_RIG_PROTO_RIG_STATUS_LENGTH (8u)
#define SMA_RIG_PROTO_RIG_STATUS_DATA_ID (0x3cu)
#define SMA_RIG_PROTO_RIG_STATUS_HEATER_POS_ON_RAW_MIN (0)
#define SMA_RIG_PROTO_RIG_STATUS_HEATER_POS_ON_RAW_MAX (1)
#define SMA_RIG_PROTO_RIG_STATUS_HEATER_POS_ON_SCALE (1.0f)
#define SMA_RIG_PROTO_RIG_STATUS_HEATER_NEG_ON_RAW_MIN (0)
#define SMA_RIG_PROTO_RIG_STATUS_HEATER_NEG_ON_RAW_MAX (1)
#define SMA_RIG_PROTO_RIG_STATUS_HEATER_NEG_ON_SCALE (1.0f)
#define SMA_RIG_PROTO_RIG_STATUS_RIG_STATE_RAW_MIN (0)
#define SMA_RIG_PROTO_RIG_STATUS_RIG_STATE_RAW_MAX (2)
#define SMA_RIG_PROTO_RIG_STATUS_RIG_STATE_SCALE (1.0f)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_POS_VALID_RAW_MIN (0)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_POS_VALID_RAW_MAX (1)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_POS_VALID_SCALE (1.0f)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_NEG_VALID_RAW_MIN (0)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_NEG_VALID_RAW_MAX (1)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_NEG_VALID_SCALE (1.0f)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_POS_RAW_MIN (0)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_POS_RAW_MAX (2500)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_POS_SCALE (0.1f)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_NEG_RAW_MIN (0)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_NEG_RAW_MAX (2500)
#define SMA_RIG_PROTO_RIG_STATUS_TEMP_NEG_SCALE (0.1f)
#define SMA_RIG_PROTO_RIG_STATUS_RIG_FAULT_RAW_MIN (0)
#define SMA_RIG_PROTO_RIG_STATUS_RIG_FAULT_RAW_MAX (255)
#define SMA_RIG_PROTO_RIG_STATUS_RIG_FAULT_SCALE (1.0f)
#define SMA_RIG_PROTO_RIG_STATUS_REJECTED_CMDS_RAW_MIN (0)
#define SMA_RIG_PROTO_RIG_STATUS_REJECTED_CMDS_RAW_MAX (255)
#define SMA_RIG_PROTO_RIG_STATUS_REJECTED_CMDS_SCALE (1.0f)

/* ControllerStatus: Controller -> Rig */
#define SMA_RIG_PROTO_CONTROLLER_STATUS_ID (0x150u)
#define SMA_RIG_PROTO_CONTROLLER_STATUS_LENGTH (4u)
#define SMA_RIG_PROTO_CONTROLLER_STATUS_DATA_ID (0x4du)
/* every signal of a ControllerStatus frame (4 bytes) within its DBC range */
bool sma_rig_controller_status_in_range(const uint8_t *data);

/* Reference: OuterLoop -> Controller */
#define SMA_RIG_PROTO_REFERENCE_ID (0x160u)
#define SMA_RIG_PROTO_REFERENCE_LENGTH (8u)
#define SMA_RIG_PROTO_REFERENCE_DATA_ID (0x5eu)

/* OperatorCommand: Operator -> Controller */
#define SMA_RIG_PROTO_OPERATOR_COMMAND_ID (0x170u)
#define SMA_RIG_PROTO_OPERATOR_COMMAND_LENGTH (4u)
#define SMA_RIG_PROTO_OPERATOR_COMMAND_DATA_ID (0x6fu)

typedef struct {
    uint16_t id;
    uint8_t length;
    uint8_t data_id;
} sma_rig_proto_message_t;

#define SMA_RIG_PROTO_MESSAGE_COUNT (6u)
/* every message of the DBC, in its order */
extern const sma_rig_proto_message_t sma_rig_proto_messages[SMA_RIG_PROTO_MESSAGE_COUNT];

#endif
