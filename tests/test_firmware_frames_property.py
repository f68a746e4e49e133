"""The supervisor's safety, at the level of frames: for any sequence of received frames, valid
or not, the controller node never commands a duty outside [0, 1], never both wires, and
never a heater from an encoder report older than the staleness limit."""
from pathlib import Path

import can
from hypothesis import given, settings, strategies as st

from drivers.protocol import load_protocol
from firmware_model.dbc_facts import RigState
from hil.bench import assembly
from hil.bench import config

CFG = config.load(Path(__file__).resolve().parent.parent / "bench_configs" / "virtual_rig.toml")
PROTO = load_protocol()
HC = PROTO.codec("HeaterCommand")
I_P, I_N = HC.signals.index("duty_pos"), HC.signals.index("duty_neg")
STALE_TICKS = int(CFG.runner.watchdog_s * CFG.controller.rate_Hz + 1e-9)


class CaptureBus(can.BusABC):
    """A complete (if trivial) BusABC: keeps what is sent, never receives."""

    def __init__(self):
        self.sent = []
        super().__init__(channel="capture")

    def send(self, msg, timeout=None):
        self.sent.append(msg)

    def _recv_internal(self, timeout):
        return None, False


report_tx = PROTO.sender("EncoderReport")
status_tx = PROTO.sender("RigStatus")

frame = st.one_of(
    st.tuples(st.just("report"), st.integers(0, 255), st.floats(-0.6, 0.6), st.floats(-50, 50)),
    st.tuples(st.just("status"), st.sampled_from(list(RigState)), st.floats(0, 250)),
    st.tuples(st.just("garbage"), st.sampled_from([0x110, 0x140, 0x7FF, 0x001]),
              st.binary(min_size=0, max_size=8)),
    st.tuples(st.just("corrupt"), st.integers(0, 63)),
    st.just(("nothing",)),
)


@given(st.lists(st.lists(frame, max_size=3), min_size=1, max_size=80))
@settings(max_examples=60, deadline=None)
def test_no_sequence_of_frames_makes_the_node_unsafe(ticks):
    bus = CaptureBus()
    node = assembly.controller_node(CFG, PROTO, assembly.send_port(bus), series_capacity=1000)
    node.arm()
    last_valid_report_tick = None
    for k, frames in enumerate(ticks):
        now = k * 1_000_000
        for f in frames:
            if f[0] == "report":
                data = report_tx.encode((f[1], f[2], f[3]))
            elif f[0] == "status":
                data = status_tx.encode((0, 0, f[1], 1, 1, f[2], f[2], 0, 0))
            elif f[0] == "garbage":
                data = f[2]
            elif f[0] == "corrupt":
                d = bytearray(report_tx.encode((1, 0.1, 0.0)))
                d[f[1] // 8] ^= 1 << (f[1] % 8)
                data = bytes(d)
            else:
                continue
            fid = {"report": 0x110, "status": 0x140, "corrupt": 0x110}.get(f[0]) or f[1]
            before = node.report_tick
            node.handle(can.Message(arbitration_id=fid, data=data, is_extended_id=False,
                                    check=False), now)
            if node.report_tick != before:
                last_valid_report_tick = k
        n_before = len(bus.sent)
        node.tick(now)
        for m in bus.sent[n_before:]:
            if m.arbitration_id != HC.frame_id:
                continue
            v = HC.decode(m.data)
            dp, dn = v[I_P], v[I_N]
            assert 0.0 <= dp <= 1.0 and 0.0 <= dn <= 1.0
            assert dp == 0.0 or dn == 0.0
            if dp > 0 or dn > 0:
                assert last_valid_report_tick is not None
                assert k - last_valid_report_tick <= STALE_TICKS
    bus.shutdown()


def test_the_property_is_not_vacuous_a_clean_sequence_heats():
    bus = CaptureBus()
    node = assembly.controller_node(CFG, PROTO, assembly.send_port(bus), series_capacity=1000)
    node.arm()
    for k in range(5):
        now = k * 1_000_000
        node.handle(can.Message(arbitration_id=0x140, data=status_tx.encode((0, 0, 1, 1, 1, 0, 0, 0, 0)),
                                is_extended_id=False), now)
        node.handle(can.Message(arbitration_id=0x110, data=report_tx.encode((k, 0.0, 0.0)),
                                is_extended_id=False), now)
        node.tick(now)
    cmds = [HC.decode(m.data) for m in bus.sent if m.arbitration_id == HC.frame_id]
    assert any(v[I_P] > 0 for v in cmds)        # 0 rad, set-point 14.3 deg: heat the pos wire
    bus.shutdown()
