/* Generated from drivers/sma_rig.dbc by python rig_firmware/gen.py: do not edit.
 * tests/test_fw_generated.py fails when this file and the DBC disagree. */
#include "sma_rig_protocol.h"
#include "sma_rig.h"

bool sma_rig_heater_command_in_range(const uint8_t *data)
{
    struct sma_rig_heater_command_t m;
    (void)sma_rig_heater_command_unpack(&m, data, 8u);
    return sma_rig_heater_command_crc_is_in_range(m.crc) &&
           sma_rig_heater_command_counter_is_in_range(m.counter) &&
           sma_rig_heater_command_echo_is_in_range(m.echo) &&
           sma_rig_heater_command_duty_pos_is_in_range(m.duty_pos) &&
           sma_rig_heater_command_duty_neg_is_in_range(m.duty_neg);
}

bool sma_rig_controller_status_in_range(const uint8_t *data)
{
    struct sma_rig_controller_status_t m;
    (void)sma_rig_controller_status_unpack(&m, data, 4u);
    return sma_rig_controller_status_crc_is_in_range(m.crc) &&
           sma_rig_controller_status_counter_is_in_range(m.counter) &&
           sma_rig_controller_status_state_is_in_range(m.state) &&
           sma_rig_controller_status_fault_code_is_in_range(m.fault_code);
}

const sma_rig_proto_message_t sma_rig_proto_messages[SMA_RIG_PROTO_MESSAGE_COUNT] = {
    {0x110u, 8u, 0x1au},   /* EncoderReport */
    {0x120u, 8u, 0x2bu},   /* HeaterCommand */
    {0x140u, 8u, 0x3cu},   /* RigStatus */
    {0x150u, 4u, 0x4du},   /* ControllerStatus */
    {0x160u, 8u, 0x5eu},   /* Reference */
    {0x170u, 4u, 0x6fu},   /* OperatorCommand */
};
