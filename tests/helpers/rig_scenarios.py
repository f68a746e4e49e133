"""Scripted scenarios for the rig equality test, one or more rules each, with what the
Python rig must do in them written out (docs/protocol.md, "Timing and timeouts"): the
expectations check that a scenario exercises its rules, independently of the C core.

``SCENARIOS``: name -> (bench overrides, builder); a builder returns the steps and a check
``expect(outcomes)`` of the Python rig's outcomes."""
from __future__ import annotations

from firmware_model.dbc_facts import ControllerState as CS
from firmware_model.dbc_facts import RigFault as RF
from firmware_model.dbc_facts import RigState as RS
from tests.helpers.rig_oracle import PROTO, Step
from tests.helpers.rig_scripts import ID, Controller

PERIOD = 1000                     # µs, the benches' rig.rate_Hz = 1000
LIMIT = 120_000                   # mK, thermal.temp_limit_K = 120


class Script:
    """Steps one period apart; frames queued for the next step arrive just before it."""

    def __init__(self, t0: int = 5000):
        self.now, self.steps, self.ctl, self.queue = t0, [], Controller(), []
        self.counts, self.temps = 0, (20_000, 20_000)

    @property
    def last_seq(self) -> int:     # seq of the last report sent
        return len(self.steps) & 0xFF

    def frame(self, f: tuple, at: int | None = None) -> None:
        self.queue.append((self.now - 300 if at is None else at, *f))

    def status(self, state: int, **kw) -> None:
        self.frame(self.ctl.status(state, **kw))

    def command(self, pos: int = 0, neg: int = 0, echo: int | None = None, at=None, **kw):
        self.frame(self.ctl.command(self.last_seq if echo is None else echo, pos, neg, **kw), at)

    def tick(self, n: int = 1, dt: int = PERIOD, judge: int = 0, **each) -> int:
        """Advance ``n`` steps (``each``: a frame-queuing call per step: status=, command=)."""
        for _ in range(n):
            if "status" in each:
                self.status(each["status"])
            if "command" in each:
                self.command(*each["command"])
            frames = tuple(sorted(self.queue, key=lambda f: f[0]))
            self.queue = []
            self.steps.append(Step(self.now, frames, self.counts, self.temps, judge))
            self.now += dt
        return len(self.steps) - 1

    def armed(self) -> int:
        self.status(CS.IDLE)
        self.tick()
        self.status(CS.ARMED)
        return self.tick()


def _status_values(outs, k):
    for fid, data in outs[k].frames:
        if fid == ID["RigStatus"]:
            return PROTO.db.get_message_by_frame_id(fid).decode(data, decode_choices=False)
    return None


def arm_run_disarm():
    s = Script()
    s.command(5000)
    k_ignored = s.tick(5)                                  # DISARMED: commands ignored
    k_arm = s.armed()
    k_run = s.tick(30, status=CS.RUNNING, command=(3000, 0))
    s.status(CS.IDLE)
    k_idle = s.tick()
    s.tick(15)

    def expect(o):
        assert o[0].state == RS.DISARMED and o[k_ignored].duty == (0, 0)
        assert o[k_arm].state == RS.ARMED and o[k_run].duty == (3000, 0)
        assert any(_status_values(o, k) and _status_values(o, k)["heater_pos_on"] == 1
                   for k in range(k_arm + 2, k_run))
        assert (o[k_idle].state, o[k_idle].fault, o[k_idle].duty) == (RS.DISARMED, RF.NONE, (0, 0))
        assert sum(_status_values(o, k) is not None for k in range(len(o))) == (len(o) + 9) // 10
    return s.steps, expect


def timeouts_latches_and_relay():
    s = Script()
    s.tick(100)                                            # 100 ms DISARMED, then arming:
    k_arm = s.armed()                                      # the timer starts at the arming
    s.tick(10, command=(2000, 0))
    k_last = s.tick(1, command=(2000, 0))
    k_timeout = s.tick(25, status=CS.ARMED)                # ARMED keeps coming: re-arms
    s.status(CS.ARMED)
    k_rearm = s.tick(1, command=(0, 0))
    s.status(CS.FAULT)
    k_fault = s.tick(1, command=(0, 1000))
    s.temps = (LIMIT, 0)                                   # at the limit while latched
    k_hot = s.tick()
    s.temps = (30_000, 0)
    s.status(CS.ARMED)
    k_after = s.tick(5)

    def expect(o):
        assert o[k_arm + 10].state == RS.ARMED               # not timed out by the 100 ms
        # the last command arrived 300 µs before step k_last: 20.3 ms later, 20 steps on
        assert o[k_last + 19].state == RS.ARMED
        assert (o[k_last + 20].state, o[k_last + 20].fault) == (RS.LATCHED_OFF, RF.CMD_TIMEOUT)
        assert o[k_timeout].state == RS.ARMED and o[k_rearm].state == RS.ARMED
        assert o[k_fault].fault == RF.CTRL_FAULT and o[k_fault].first_fault == RF.CMD_TIMEOUT
        assert o[k_hot].fault == RF.CTRL_FAULT and o[k_hot].relay_open
        assert o[k_after].state == RS.LATCHED_OFF and o[k_after].relay_open
    return s.steps, expect


def status_timeout_and_drain():
    s = Script()
    k_arm = s.armed()
    s.tick(52, command=(1000, 0))                          # statuses stop after arming
    s.status(CS.ARMED)
    k_rearm = s.tick(5, status=CS.RUNNING, command=(0, 2000))
    t_cmd = s.now - 300 - PERIOD                           # the last command's arrival
    s.now = t_cmd + 25_000                                 # a stall: 25 ms later, but the
    k_stall = s.tick(1, judge=t_cmd + 19_000)              # drain began at 19 ms
    k_late = s.tick(1)

    def expect(o):
        # the last status arrived 300 µs before step k_arm: 50.3 ms later, 50 steps on
        assert o[k_arm + 49].state == RS.ARMED
        assert o[k_arm + 50].fault == RF.CTRL_STATUS_TIMEOUT
        assert o[k_rearm].state == RS.ARMED and o[k_stall].state == RS.ARMED
        assert o[k_late].fault == RF.CMD_TIMEOUT
    return s.steps, expect


def stale_unknown_and_zero_duty():
    s = Script()
    s.armed()
    s.tick(8, status=CS.RUNNING, command=(2000, 0))
    s.command(5000, echo=s.last_seq - 6)                   # 6 ms old: refused
    k_old = s.tick()
    s.command(5000, echo=s.last_seq + 100)                 # never sent: refused
    k_unknown = s.tick()
    s.command(3000)
    s.command(4000)                                        # the same report again: refused
    k_twice = s.tick()
    s.tick(6)                                              # reports left unanswered
    s.command(0, 7000, echo=s.last_seq - 5, at=s.now - 999)  # sent 5001 µs before: refused
    k_older = s.tick()
    s.command(0, 6000, echo=s.last_seq - 4, at=s.now)      # 5000 µs, the max age: applied
    k_edge = s.tick()
    s.command(0, 0, echo=s.last_seq - 9)                   # zero duty, old: applied
    k_zero = s.tick()
    s.command(6000, 0)
    s.tick()
    s.command(0, 0, echo=s.last_seq + 77)                  # zero duty, never sent: applied
    k_zero2 = s.tick()
    s.tick(3, command=(1000, 0))

    def expect(o):
        assert o[k_old].duty == (2000, 0) and o[k_unknown].duty == (2000, 0)
        assert o[k_twice].duty == (3000, 0)
        assert o[k_older].duty == (3000, 0) and o[k_edge].duty == (0, 6000)
        assert o[k_zero].duty == (0, 0) and o[k_zero2].duty == (0, 0)
        assert o[-1].counts["stale_commands"] == 4 and o[-1].state == RS.ARMED
    return s.steps, expect


def e2e_checks():
    s = Script()
    bad = s.ctl.status(CS.ARMED)                           # ControllerStatus padded to 8 bytes,
    pad = bytearray(bad[2] + b"\0" * 4)                    # its CRC right for 8
    from drivers.protocol.e2e import p02_crc
    pad[0] = p02_crc(pad, PROTO.codec("ControllerStatus").e2e.data_id)
    s.frame((bad[0], False, bytes(pad)))
    k_pad = s.tick()
    s.ctl.counter["ControllerStatus"] = 0
    s.armed()
    s.tick(3, status=CS.RUNNING, command=(1000, 0))
    f = s.ctl.command(s.last_seq, 9000, 0)
    s.frame((f[0], False, bytes([f[2][0] ^ 0x10]) + f[2][1:]))   # a flipped CRC bit
    k_crc = s.tick()
    s.command(2000)
    s.command(8000, echo=s.last_seq, skip=-1)              # its counter repeated
    k_rep = s.tick()
    s.command(3000, skip=3)                                # 3 lost: beyond tolerance 1
    k_skip = s.tick()
    s.command(4000)                                        # in sequence again: taken
    k_resync = s.tick()
    f = s.ctl.command(s.last_seq, 5000, 0)
    short = bytearray(f[2][:7])
    short[0] = p02_crc(short, PROTO.codec("HeaterCommand").e2e.data_id)
    s.frame((f[0], False, bytes(short)))
    k_short = s.tick()
    s.command(10_001)                                      # duty beyond 1
    k_range = s.tick()
    s.status(6)                                            # state beyond FAULT (4)
    k_srange = s.tick(1, command=(0, 0))
    s.tick(2, command=(0, 0))
    for _ in range(30):                                    # rejected commands saturate
        for _ in range(10):
            f = s.ctl.command(s.last_seq, 1, 0)
            s.frame((f[0], False, bytes([f[2][0] ^ 1]) + f[2][1:]))
        s.tick()

    def expect(o):
        assert o[k_pad].state == RS.DISARMED and o[k_pad].counts["status.wrong_length"] == 1
        assert o[k_crc].duty == (1000, 0) and o[k_rep].duty == (2000, 0)
        assert o[k_skip].duty == (2000, 0) and o[k_resync].duty == (4000, 0)
        assert o[k_short].duty == (4000, 0) and o[k_range].duty == (4000, 0)
        assert o[k_srange].counts["status.range"] == 1
        assert _status_values(o, len(o) - 1 - (len(o) - 1) % 10)["rejected_cmds"] == 255
    return s.steps, expect


def overtemp_and_both():
    s = Script()
    s.armed()
    s.command(100, 100)                                    # both wires: latched
    k_both = s.tick()
    s.status(CS.ARMED)
    s.temps = (0, LIMIT - 1)                               # 1 mK below: nothing
    k_below = s.tick()
    s.status(CS.IDLE)
    s.tick()
    s.temps = (0, LIMIT)                                   # at the limit, disarmed: latched
    k_hot = s.tick()
    s.temps = (0, 0)
    s.status(CS.ARMED)
    k_after = s.tick(3)

    def expect(o):
        assert o[k_both].fault == RF.BOTH_DUTIES and o[k_both].counts["rejected_cmds"] == 1
        assert o[k_below].state == RS.ARMED and o[k_hot].fault == RF.OVERTEMP
        assert o[k_after].state == RS.LATCHED_OFF and o[k_after].relay_open
        assert o[k_after].first_fault == RF.BOTH_DUTIES
    return s.steps, expect


def thermistor_lost():
    s = Script()
    s.armed()
    s.command(100, 0)
    k_heating = s.tick()
    s.temps = (None, 20_000)                               # the positive wire's sensor fails
    k_lost = s.tick()
    k_lost_end = s.tick(10)                                # a RigStatus goes out meanwhile
    s.temps = (20_000, 20_000)                             # back: the latch stays
    s.status(CS.ARMED)
    k_after = s.tick(10)

    def expect(o):
        assert o[k_heating].state == RS.ARMED and o[k_heating].duty == (100, 0)
        assert o[k_lost].fault == RF.OVERTEMP and o[k_lost].relay_open and o[k_lost].duty == (0, 0)
        assert o[k_after].state == RS.LATCHED_OFF and o[k_after].relay_open
        st = [v for v in (_status_values(o, k) for k in range(k_lost, k_lost_end + 1)) if v]
        assert st and all(v["temp_pos_valid"] == 0 and v["temp_neg_valid"] == 1 for v in st)
    return s.steps, expect


def encoder_and_clamps():
    s = Script()
    s.counts = 1234                                        # the first sample: rate 0
    s.tick()
    for k in range(40):                                    # a sweep, some ticks late
        s.counts += 37 + 5 * k
        s.tick(dt=PERIOD if k % 7 else 2 * PERIOD + 137)
    s.counts = 9000                                        # beyond 0.6 rad
    s.tick()
    s.counts = -9000                                       # and a jump beyond 600 rad/s
    k_jump = s.tick()
    s.temps = (-3_000, 260_000)                            # below ambient; beyond 250 K
    s.tick(12)

    def expect(o):
        assert o[0].rate == 0.0 and o[3].rate != 0.0
        assert abs(o[k_jump].rate) > 600
    return s.steps, expect


def strangers_on_the_bus():
    s = Script()
    s.armed()
    for fid, ext, data in ((ID["EncoderReport"], False, b"\1" * 8), (ID["RigStatus"], False, b"\2" * 8),
                           (ID["Reference"], False, b"\3" * 8), (0x7FF, False, b""),
                           (ID["HeaterCommand"], True, b"\4" * 8), (0x1234567, True, b"\5")):
        s.frame((fid, ext, data))
    k = s.tick(1, command=(500, 0))
    s.tick(3, command=(500, 0))

    def expect(o):
        c = o[k].counts
        assert (c["own_echoes"], c["ignored"], c["unknown_id"]) == (2, 1, 3)
    return s.steps, expect


HOT_BENCH = ("thermal.temp_limit_K=300",)
SCENARIOS = {
    "arm_run_disarm": ((), arm_run_disarm),
    "timeouts_latches_and_relay": ((), timeouts_latches_and_relay),
    "status_timeout_and_drain": ((), status_timeout_and_drain),
    "stale_unknown_and_zero_duty": ((), stale_unknown_and_zero_duty),
    "e2e_checks": ((), e2e_checks),
    "overtemp_and_both": ((), overtemp_and_both),
    "thermistor_lost": ((), thermistor_lost),
    "encoder_and_clamps": (HOT_BENCH, encoder_and_clamps),
    "strangers_on_the_bus": ((), strangers_on_the_bus),
}
