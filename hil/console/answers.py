"""Whether the controller took an operator command, as its ControllerStatus frames show
it (``hil.console.monitor`` feeds them; no clock, no I/O: pure bookkeeping).

An OperatorCommand has no answer frame of its own: the controller's state is the answer.
ARM is taken when the status says ARMED or RUNNING, CLEAR when it leaves FAULT, DISARM
when it says IDLE.  A command still not taken after ``ANSWER_NS`` of statuses is refused,
and the operator is told why and what to do (an ARM while latched: "c (clear) first").
A taken ARM waits for the rig too: a rig that has not armed within ``RIG_ARM_NS`` (its
relay open after an over-temperature, say) is said as well.
"""
from __future__ import annotations

from firmware_model.dbc_facts import OperatorAction

# judged on the statuses (every 10 ms) read this long after the command went out: ten of
# them, so a status already in flight when it went out (the monitor reads behind the bus
# by a few ms at most) is not taken for the answer
ANSWER_NS = 100_000_000
RIG_ARM_NS = 500_000_000      # the rig arms on the first ARMED status: 10 ms, plus the load
TAKEN = {OperatorAction.ARM: ("ARMED", "RUNNING"), OperatorAction.CLEAR: ("IDLE", "ARMED", "RUNNING"),
         OperatorAction.DISARM: ("IDLE",)}


def refusal(action: OperatorAction, state: str, fault: str) -> str:
    """What to tell the operator when the controller's status did not take ``action``."""
    if state == "FAULT":
        if action == OperatorAction.CLEAR:
            return (f"clear refused: the controller stays latched ({fault}), a cause is still "
                    "there (a stale or out-of-range sample, E2E errors, a wire above "
                    "derate_start_K: docs/safety.md)")
        if action == OperatorAction.DISARM:
            return (f"disarm: nothing to do, the controller is latched ({fault}) with its "
                    "heaters off; c (clear) leaves FAULT for IDLE")
        return f"arm refused: the controller is latched ({fault}); c (clear) first, then a (arm)"
    if state == "BOOT":
        return f"{action.name.lower()} refused: the controller is still booting"
    return (f"{action.name.lower()} not taken: the controller is {state} "
            f"{ANSWER_NS // 1_000_000} ms later (the frame lost?)")


class Asked:
    """An ARM, DISARM or CLEAR this console sent, until its answer is known."""
    __slots__ = ("action", "sent_ns", "taken_ns")

    def __init__(self, action: OperatorAction, sent_ns: int):
        self.action, self.sent_ns = action, sent_ns
        self.taken_ns = None          # when a status showed it taken (ARM: the rig next)


class Answers:
    def __init__(self):
        self.waiting: list[Asked] = []

    def asked(self, action: int, now_ns: int, state: str | None) -> list[str]:
        """The console sent ``action`` now, the controller last seen in ``state``; events."""
        action = OperatorAction(action)
        if action == OperatorAction.CLEAR and state not in (None, "FAULT"):
            return [f"clear: nothing is latched (controller {state})"]
        if action == OperatorAction.ARM and state in ("ARMED", "RUNNING"):
            return [f"arm: the controller is armed already ({state})"]
        self.waiting = [a for a in self.waiting if a.action != action] + [Asked(action, now_ns)]
        return []

    def judge(self, now_ns: int, ctl: dict, rig: dict) -> list[str]:
        """The commands waiting, on the states last seen (``ctl``, ``rig``: state, fault);
        the events to say."""
        events, left = [], []
        for a in self.waiting:
            if a.taken_ns is None and ctl["state"] in TAKEN[a.action]:
                a.taken_ns = now_ns
            if a.taken_ns is not None:
                if a.action != OperatorAction.ARM or rig["state"] == "ARMED":
                    continue                                     # done
                if now_ns - a.taken_ns >= RIG_ARM_NS:
                    events.append(f"arm: the controller is {ctl['state']} but the rig has not "
                                  f"armed ({rig['state'] or 'no RigStatus'}, {rig['fault'] or '-'}):"
                                  " it arms only on an ARMED status, with its relay closed "
                                  "(docs/safety.md)")
                    continue
            elif now_ns - a.sent_ns >= ANSWER_NS:
                events.append(refusal(a.action, ctl["state"] or "silent", ctl["fault"] or "-"))
                continue
            left.append(a)
        self.waiting = left
        return events
