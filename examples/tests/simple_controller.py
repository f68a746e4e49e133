"""A controller under test: a proportional law in a dozen lines of python-can and cantools
(no sma-hil import), speaking the rig's DBC with its E2E counter and CRC.

    python simple_controller.py BUS_CONFIG_JSON DBC_PATH [TARGET_DEG]
"""
import json
import math
import sys

import can
import cantools
from cantools.autosar.end_to_end import compute_profile2_crc

db = cantools.database.load_file(sys.argv[2])
target = math.radians(float(sys.argv[3]) if len(sys.argv) > 3 else 8.0)
counters = {}


def send(bus, name, **signals):
    m = db.get_message_by_name(name)
    counters[name] = c = (counters.get(name, -1) + 1) % 16
    data = bytearray(m.encode({"crc": 0, "counter": c, **signals}))
    data[0] = compute_profile2_crc(bytes(data), m.dbc.attributes["E2EDataID"].value)
    bus.send(can.Message(arbitration_id=m.frame_id, data=data, is_extended_id=False))


with can.Bus(**json.loads(sys.argv[1])) as bus:
    report, reports = db.get_message_by_name("EncoderReport"), 0
    for msg in iter(lambda: bus.recv(1.0), None):       # ends after 1 s of silence
        if msg.arbitration_id == report.frame_id:
            r = report.decode(msg.data)
            if reports % 10 == 0:                       # a heartbeat every 10 ms
                send(bus, "ControllerStatus", state="ARMED", fault_code="NONE")
            duty = min(1.0, max(0.0, 20.0 * (target - r["angle"])))
            send(bus, "HeaterCommand", echo=r["seq"], duty_pos=duty, duty_neg=0.0)
            reports += 1
