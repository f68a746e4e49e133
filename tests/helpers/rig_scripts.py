"""Scripts for the rig equality tests: frames built with cantools and the project's E2E
(independent of the C code), a controller that mostly behaves, and random sequences that
hit every rule of the rig (timeouts, bad CRC, repeated and skipped counters, wrong lengths,
out-of-range and both-on duties, stale and unknown echoes, over-temperature, re-arming,
late ticks, own echoes and strangers on the bus)."""
from __future__ import annotations

import random

from drivers.protocol.e2e import p02_crc
from firmware_model.dbc_facts import ControllerState as CS
from tests.helpers.rig_oracle import PROTO, Step

MSG = {n: c for n, c in PROTO.messages.items()}
ID = {n: c.frame_id for n, c in MSG.items()}
OWN = (ID["EncoderReport"], ID["RigStatus"])


def frame(name: str, counter: int, **raw) -> bytes:
    """A frame of ``name`` from raw values (missing ones 0), counter and CRC filled in."""
    codec = MSG[name]
    values = {s: 0 for s in codec.signals}
    values.update(raw, counter=counter & 0xF)
    data = bytearray(codec.message.encode(values, scaling=False, strict=False))
    data[0] = p02_crc(data, codec.e2e.data_id)
    return bytes(data)


class Controller:
    """The controller's frames, with their own alive counters."""

    def __init__(self):
        self.counter = {"HeaterCommand": 0, "ControllerStatus": 0}
        self.last: dict[str, bytes] = {}

    def next(self, name: str, skip: int = 0, **raw) -> bytes:
        c = self.counter[name] = (self.counter[name] + skip) & 0xF
        self.counter[name] = (c + 1) & 0xF
        data = frame(name, c, **raw)
        self.last[name] = data
        return data

    def status(self, state: int, **kw) -> tuple:
        return ID["ControllerStatus"], False, self.next("ControllerStatus", state=state, **kw)

    def command(self, echo: int, pos: int = 0, neg: int = 0, **kw) -> tuple:
        return ID["HeaterCommand"], False, self.next("HeaterCommand", echo=echo & 0xFF,
                                                     duty_pos=pos, duty_neg=neg, **kw)


def _mutate(rng: random.Random, ctl: Controller, f: tuple, p: dict) -> list:
    """Perturb one frame of the controller's as the sequence's knobs say."""
    fid, ext, data = f
    name = "HeaterCommand" if fid == ID["HeaterCommand"] else "ControllerStatus"
    r = rng.random()
    if r < p["bad_crc"]:
        return [(fid, ext, bytes([data[0] ^ (1 << rng.randrange(8))]) + data[1:])]
    r -= p["bad_crc"]
    if r < p["repeat"]:
        return [f, (fid, ext, data)]                      # the same frame twice
    r -= p["repeat"]
    if r < p["skip"]:
        ctl.counter[name] = (ctl.counter[name] + rng.randint(1, 5)) & 0xF
        return [f]
    r -= p["skip"]
    if r < p["length"]:
        cut = data[:rng.randrange(len(data))] if rng.random() < 0.5 else (data + b"\0" * 4)[:8]
        fixed = bytearray(cut)
        if len(fixed) > 1 and rng.random() < 0.5:        # a CRC right for its own length
            fixed[0] = p02_crc(fixed, MSG[name].e2e.data_id)
        return [(fid, ext, bytes(fixed))]
    return [f]


def _strangers(rng: random.Random, p: dict) -> list:
    out = []
    if rng.random() < p["stranger"]:
        kind = rng.randrange(5)
        data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 8)))
        fid = (rng.choice(OWN), False) if kind == 0 else (ID["Reference"], False) if kind == 1 \
            else (rng.randrange(0x800), False) if kind == 2 else \
            (rng.choice((ID["HeaterCommand"], ID["ControllerStatus"])), True) if kind == 3 \
            else (rng.randrange(1 << 29), True)
        out.append((*fid, data))
    return out


def knobs(rng: random.Random) -> dict:
    """One sequence's character: how often each kind of trouble happens."""
    return {"bad_crc": rng.choice((0, 0.005, 0.03)), "repeat": rng.choice((0, 0.005, 0.02)),
            "skip": rng.choice((0, 0.005, 0.02)), "length": rng.choice((0, 0.003, 0.01)),
            "range": rng.choice((0, 0.003, 0.02)), "both": rng.choice((0, 0.001, 0.005)),
            "stale": rng.choice((0, 0.02, 0.1)), "duplicate": rng.choice((0, 0.01, 0.05)),
            "drop_cmd": rng.choice((0.0, 0.02, 0.1)), "cmd_outage": rng.choice((0, 0.0005, 0.002)),
            "status_outage": rng.choice((0, 0.0005, 0.002)), "stranger": rng.choice((0, 0.05)),
            "late": rng.choice((0, 0.005, 0.02)), "jitter_us": rng.choice((0, 50, 300)),
            "judge": rng.choice((0, 0.3, 1.0)), "hot": rng.random() < 0.2,
            "state_change": rng.choice((0, 0.001, 0.005))}


def _cycle(rng: random.Random) -> list:
    """IDLE, ARMED until the rig follows, RUNNING; then FAULT, IDLE or BOOT (µs each)."""
    end = rng.choice((CS.FAULT, CS.IDLE, CS.IDLE, CS.BOOT))
    return [(CS.IDLE, rng.randint(5_000, 40_000)), (CS.ARMED, rng.randint(10_000, 30_000)),
            (CS.RUNNING, rng.randint(50_000, 600_000)), (end, rng.randint(5_000, 30_000))]


def random_script(seed: int, n: int, period_us: int, cpr: int, limit_mK: int) -> list[Step]:
    rng = random.Random(seed)
    p = knobs(rng)
    ctl = Controller()
    steps: list[Step] = []
    now = 1000 + rng.randrange(10_000) + period_us
    prev = now - period_us
    cstate, next_status, outage_until, silent_until = CS.IDLE, now, 0, 0
    cycle, phase_end = _cycle(rng), now
    counts, temps = rng.randint(-200, 200), [rng.randint(-5000, 60_000) for _ in range(2)]
    hot_at = rng.randrange(n) if p["hot"] else None
    pending = []
    for k in range(n):
        frames = list(pending)
        pending = []
        lo = prev + 1
        if now >= phase_end:                            # the controller's handshake cycle
            cycle = cycle[1:] or _cycle(rng)
            cstate, phase_end = cycle[0][0], now + cycle[0][1]
        if rng.random() < p["state_change"]:
            cstate = rng.choice((CS.BOOT, CS.IDLE, CS.ARMED, CS.RUNNING, CS.FAULT))
        if rng.random() < p["status_outage"]:
            outage_until = now + rng.randint(20_000, 120_000)
        while next_status <= now:
            if next_status >= outage_until:
                extra = {"state": rng.randint(5, 7)} if rng.random() < p["range"] else {}
                f = ctl.status(extra.pop("state", cstate))
                frames += [(rng.randint(lo, now), *g) for g in _mutate(rng, ctl, f, p)]
            next_status += 10_000 + rng.randint(-p["jitter_us"], p["jitter_us"])
        if rng.random() < p["cmd_outage"]:
            silent_until = now + rng.randint(10_000, 60_000)
        if k > 0 and now >= silent_until and rng.random() >= p["drop_cmd"]:
            echo = k                                    # the last report's seq: step k-1's
            if rng.random() < p["stale"]:
                echo = k - rng.randint(1, 20) if rng.random() < 0.8 else rng.randrange(256)
            duty = rng.randint(0, 10_000) if rng.random() < 0.7 else 0
            pos, neg = (duty, 0) if rng.random() < 0.5 else (0, duty)
            if rng.random() < p["both"]:
                pos, neg = rng.randint(1, 10_000), rng.randint(1, 10_000)
            if rng.random() < p["range"]:
                pos = rng.randint(10_001, 65_535)
            for _ in range(2 if rng.random() < p["duplicate"] else 1):
                f = ctl.command(echo, pos, neg)
                frames += [(rng.randint(lo, now), *g) for g in _mutate(rng, ctl, f, p)]
        frames += [(rng.randint(lo, now), *g) for g in _strangers(rng, p)]
        frames.sort(key=lambda x: x[0])
        judge = 0
        if rng.random() < p["judge"] and frames:
            judge = rng.randint(max(lo, frames[0][0] - 200), now)
        counts += rng.randint(-40, 40) if rng.random() < 0.9 else rng.randint(-3000, 3000)
        counts = max(-9000, min(9000, counts))          # beyond 0.6 rad at 65536 counts
        for w in (0, 1):
            temps[w] += rng.randint(-300, 300)
            if rng.random() < 0.05:
                temps[w] = temps[w] // 100 * 100 + 50   # a tie of RigStatus' 0.1 K
            temps[w] = max(-10_000, min(limit_mK - 1000, temps[w]))
        if hot_at is not None and k >= hot_at:
            temps[k % 2] = limit_mK + rng.randint(-2, 40_000)
        steps.append(Step(now, tuple(frames), counts * cpr // 65536, tuple(temps), judge))
        prev = now
        step = period_us
        if rng.random() < p["late"]:
            step = period_us * rng.randint(2, 25) if rng.random() < 0.9 else 70_000
        now += max(1, step + rng.randint(-p["jitter_us"], p["jitter_us"]))
    return steps
