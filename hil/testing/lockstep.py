"""The bench on simulated time: the virtual rig's node and the controller's node, the
very objects the real-time processes run, in this process on python-can's in-process
``virtual`` bus, one period at a time (``hil.runtime.lockstep``, the nodes and their buses
from ``hil.bench.assembly.lockstep``: the rig reports at t, the controller answers at
t + 100 us, the rig applies it at t + 200 us).
Deterministic, and as fast as the machine computes (docs/testing.md, "Measured").

The monitor is a third bus on the same channel, read after every period; a frame is
stamped with the simulated time its sender sent it (the rig's at t, every other at
t + 100 us).  Injected faults go straight into the rig node (``hil.nodes.rig_control``);
a killed process stops ticking (it sends nothing more).  ``bus_config`` opens another
bus on the channel, in this process only: a controller of the test's own (controller=False)
sends between ``run_for`` calls, and the rig takes its frames in the next period.
"""
from __future__ import annotations

from drivers.errors import ConfigError
from hil.bench import assembly
from hil.nodes.rig_control import LiveFaults
from hil.runtime.lockstep import LATENCY_NS, drain
from hil.testing.bench import Bench
from hil.testing.spec import BenchSpec


class LockstepBench(Bench):
    mode = "lockstep"

    def __init__(self, spec: BenchSpec):
        super().__init__(spec)                   # (check_spec: lock-step's rig is virtual)
        cfg = self.config
        if cfg.rig.implementation == "c-sil":
            raise ConfigError(cfg.path, "rig.implementation", '"c-sil" runs the C firmware as '
                              "a process of its own on the bus, in real time; lock-step runs "
                              'the Python rig in this process: use mode="realtime" '
                              "(--sma-mode realtime)")
        self._ls = ls = assembly.lockstep(self.config, self.protocol, controller=self.controller,
                                          monitor=True, prefix="sma-bench")
        self.bus_config = {"interface": "virtual", "channel": ls.channel}
        self.bus = ls.monitor
        self._open_trace(ls.channel)
        self.rig, self.ctl = ls.rig, ls.ctl
        self.live = LiveFaults(self.rig, ls.rig_bus)
        self.period_ns = self.rig.period_ns
        self._rig_ids = self.rig.own_ids
        self._k = 0
        self._alive = {"rig": True, "controller": self.controller}
        self._kills: dict[int, tuple[str, int]] = {}
        self._next_kill = 1
        if self.controller:
            ls.arm()                              # ARMED before the rig's first tick
            self._take(0)

    # -- time -------------------------------------------------------------------------
    def time(self) -> float:
        return self._k * self.period_ns * 1e-9

    def _now_ns(self) -> int:
        return self._k * self.period_ns

    def _period(self) -> None:
        t = self._now_ns()
        for key, (which, at) in list(self._kills.items()):
            if t >= at:
                self._alive[which] = False
                del self._kills[key]
        self._ls.period(t, rig_alive=self._alive["rig"],
                        controller_alive=self._alive["controller"])
        self._take(t)
        self._k += 1

    def _take(self, t_ns: int) -> None:
        for msg in drain(self.bus):
            at = t_ns if msg.arbitration_id in self._rig_ids else t_ns + LATENCY_NS
            msg.timestamp = at * 1e-9
            self.store.observe(msg, at * 1e-9)
            if self.trace is not None:
                self.trace.write(msg)

    def _stamp(self) -> float:
        return self.time()

    def _advance(self, seconds: float, until=None) -> bool:
        periods = -(-int(round(seconds * 1e9)) // self.period_ns)       # ceil
        for _ in range(periods):
            self._period()
            if until is not None and until():
                return True
        return False

    def _rig_latency(self) -> dict:
        return self.rig.latency.summary()

    # -- faults -----------------------------------------------------------------------
    def _inject_live(self, fault):
        key, start_ns = self.live.add(fault, self._now_ns())
        return key, None if start_ns is None else start_ns * 1e-9

    def _clear_live(self, key) -> float:
        return self.live.end(key, self._now_ns()) * 1e-9

    def _kill_at(self, which: str, at_s: float) -> int:
        key, self._next_kill = self._next_kill, self._next_kill + 1
        self._kills[key] = (which, int(round(at_s * 1e9)))
        return key

    def _cancel_kill(self, key) -> None:
        self._kills.pop(key, None)

    # -- teardown ---------------------------------------------------------------------
    def _stop_controller(self) -> bool:
        if not (self.controller and self._alive["controller"]):
            return False
        self.ctl.shutdown()                       # disarm: IDLE, then 0/0 last
        self._alive["controller"] = False
        return True

    def _rig_alive(self) -> bool:
        return self._alive["rig"]

    def _shutdown(self) -> None:
        self._ls.close()
