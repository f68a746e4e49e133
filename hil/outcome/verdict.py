"""Did the run hold?  One verdict per command, decided from its figures, printed first.

A :class:`Verdict` is a list of named checks, each with its value, its bound and whether
it held.  The run held when every check held; the first failed check is the reason
printed on the summary's first line and carried in ``--json`` (``verdict``).  Exit
status: 0 held, 1 ran and did not hold (``EXIT_NOT_HELD``); 2 is bad input, before any
work (``drivers.errors.ConfigError``), 130/143 an interrupted run (:func:`exit_status`).

Faults: without an expectation, any latched fault fails the run.  With
``--expect-fault NAME`` the run holds only if that fault latched and only that: the
root fault must be NAME, where a fault of one side that is the documented consequence
of the other's (the rig latches CTRL_FAULT when the controller reports FAULT; the
controller trips RIG_FAULT / RIG_STATUS_TIMEOUT when the rig latches) is not a second
fault.  NAME is a controller fault (ENCODER_TIMEOUT, E2E_ERRORS, ...) or a rig fault
(CMD_TIMEOUT, ...); a name both sides have (OVERTEMP) is taken as the controller's
unless written ``rig:OVERTEMP``.
"""
from __future__ import annotations

import signal
from dataclasses import dataclass, field

from drivers.errors import ConfigError

EXIT_HELD, EXIT_NOT_HELD, EXIT_BAD_INPUT = 0, 1, 2
MIN_STEPPED_FRACTION = 0.95

# a fault of one side that follows from the other side's (not a second fault)
RIG_CONSEQUENCES = frozenset({"CTRL_FAULT", "CTRL_STATUS_TIMEOUT"})
CONTROLLER_CONSEQUENCES = frozenset({"RIG_FAULT", "RIG_STATUS_TIMEOUT"})


def exit_status(signum: int | None, verdict: "Verdict | None") -> int:
    """128 + the signal for an interrupted run (130 SIGINT, 143 SIGTERM), else 0/1."""
    if signum is not None:
        return 128 + int(signum)
    return EXIT_HELD if verdict is None or verdict.held else EXIT_NOT_HELD


@dataclass
class Check:
    name: str
    ok: bool
    value: object
    bound: object
    reason: str = ""          # one line, for a failed check
    group: str = ""           # what it judges, for the headline ("faults", "stepping")

    def line(self) -> str:
        return f"{'ok  ' if self.ok else 'FAIL'} {self.name}: {_fmt(self.value)} (bound {_fmt(self.bound)})"


ACCEPTANCE = "acceptance bounds"      # the group counted in the headline


@dataclass
class Verdict:
    """Held says only what was judged: the headline names the checks' groups and what was
    not judged (``not_judged``: "no acceptance bounds set"), so that a HELD where only the
    faults were checked does not read as "the figures are good"."""
    what: str                       # "closed loop in real time", "offline simulation", ...
    checks: list[Check] = field(default_factory=list)
    interrupted: str | None = None  # "SIGINT" / "SIGTERM"
    not_judged: list[str] = field(default_factory=list)

    def add(self, name: str, ok: bool, value, bound, reason: str = "", group: str = "") -> None:
        self.checks.append(Check(name, bool(ok), value, bound, reason or f"{name} {_fmt(value)}"
                                 f" outside its bound {_fmt(bound)}", group))

    def note(self, text: str) -> None:
        """Something this run could have judged and did not (said in the headline)."""
        self.not_judged.append(text)

    def judged(self) -> str:
        """The checks' groups in order ("faults and 2 acceptance bounds"), ungrouped ones
        counted; "N checks passed" when no check has a group and nothing is noted."""
        n = len(self.checks)
        if not any(c.group for c in self.checks):        # "17 checks passed; 19 rows ..."
            return "; ".join([f"{n} check{'' if n == 1 else 's'} passed", *self.not_judged])
        counts: dict[str, int] = {}
        for c in self.checks:
            counts[c.group] = counts.get(c.group, 0) + 1
        parts = []
        for g, k in counts.items():
            if g == ACCEPTANCE:
                parts.append(f"{k} acceptance bound{'' if k == 1 else 's'}")
            elif g:
                parts.append(g)
            else:
                parts.append(f"{k} other check{'' if k == 1 else 's'}")
        text = ("nothing judged" if not parts else f"{parts[0]} only" if len(parts) == 1
                else ", ".join(parts[:-1]) + " and " + parts[-1])
        return "; ".join([text, *self.not_judged])

    @property
    def held(self) -> bool:
        return self.interrupted is None and all(c.ok for c in self.checks)

    @property
    def reasons(self) -> list[str]:
        out = [f"interrupted by {self.interrupted}"] if self.interrupted else []
        return out + [c.reason for c in self.checks if not c.ok]

    def headline(self) -> str:
        if self.held:
            return f"HELD: {self.what} ({self.judged()})"
        word = "INTERRUPTED" if self.interrupted else "NOT HELD"
        return f"{word}: {self.what}: {self.reasons[0]}"

    def as_dict(self) -> dict:
        return {"held": self.held, "headline": self.headline(), "reasons": self.reasons,
                "interrupted": self.interrupted, "not_judged": list(self.not_judged),
                "checks": {c.name: {"ok": c.ok, "value": c.value, "bound": c.bound}
                           for c in self.checks}}


def signal_name(signum: int | None) -> str | None:
    return None if signum is None else signal.Signals(signum).name


# -- faults ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ExpectedFault:
    side: str        # "controller" or "rig"
    name: str

    def __str__(self) -> str:
        return f"{self.side}:{self.name}"


def parse_expected_fault(text: str, controller_names, rig_names) -> ExpectedFault:
    """``NAME`` or ``controller:NAME`` / ``rig:NAME``; ConfigError naming the choices."""
    side, _, name = text.rpartition(":")
    name = name.strip().upper()
    ctl, rig = [n for n in controller_names if n != "NONE"], [n for n in rig_names if n != "NONE"]
    if side not in ("", "controller", "rig"):
        raise ConfigError("--expect-fault", text, "prefix must be controller: or rig:")
    if side in ("", "controller") and name in ctl:
        return ExpectedFault("controller", name)
    if side in ("", "rig") and name in rig:
        return ExpectedFault("rig", name)
    raise ConfigError("--expect-fault", text, f"unknown fault; controller faults: {', '.join(ctl)}; "
                      f"rig faults: {', '.join(rig)} (prefix rig: for the rig's)")



def expected_fault(text: str | None) -> ExpectedFault | None:
    """``--expect-fault``'s value against the DBC's fault tables (None: none expected)."""
    if text is None:
        return None
    from firmware_model.dbc_facts import ControllerFault, RigFault
    return parse_expected_fault(text, [f.name for f in ControllerFault], [f.name for f in RigFault])

def root_fault(controller_fault: str, rig_fault: str | None) -> tuple[str | None, str]:
    """(root, why): the one fault the two sides' latched faults amount to, or None if
    they are two independent faults.  ``rig_fault`` None: the rig's state is unknown."""
    c = None if controller_fault == "NONE" else controller_fault
    r = None if rig_fault in (None, "NONE") else rig_fault
    if c is None and r is None:
        return "", "no fault"
    if r is None or (c is not None and r in RIG_CONSEQUENCES):
        return f"controller:{c}", f"controller {c}" + (f" (rig {r} follows)" if r else "")
    if c is None or c in CONTROLLER_CONSEQUENCES:
        return f"rig:{r}", f"rig {r}" + (f" (controller {c} follows)" if c else "")
    return None, f"two faults: controller {c} and rig {r}"


def check_faults(v: Verdict, controller_fault: str, rig_fault: str | None,
                 expected: ExpectedFault | None) -> None:
    root, why = root_fault(controller_fault, rig_fault)
    if expected is None:
        v.add("fault", root == "", why, "none", f"fault latched: {why}", group="faults")
    else:
        v.add("expected_fault", root == str(expected), why, str(expected),
              f"expected {expected} only, observed {why}", group=f"the expected fault {expected}")


def check_acceptance(v: Verdict, acceptance: dict, metrics: dict,
                     shortened: tuple[float, float] | None = None) -> None:
    """The bench's ``[acceptance]`` bounds (``<figure>_max`` / ``<figure>_min``); none set
    is said in the headline.  ``shortened``: (this record's length, the bench's own) when
    the run was made shorter than the scenario the bounds were written for (``--duration
    0.3`` on a 2 s bench: BenchConfig.shortened): then they are not judged, and the headline
    says so, since a truncated scenario can neither meet nor miss them fairly (a hold
    over the last second, ten sine periods, a window after the record's end)."""
    if not acceptance:
        v.note("no acceptance bounds set")
    elif shortened is not None:
        v.note(f"{len(acceptance)} acceptance bound{'' if len(acceptance) == 1 else 's'} not "
               f"judged: the record ({shortened[0]:g} s) is shorter than the bench's "
               f"scenario ({shortened[1]:g} s) they are set for")
        return
    for key, bound in acceptance.items():
        name, _, side = key.rpartition("_")
        value = metrics.get(name)
        if value is None:
            v.add(name, False, None, f"{'<=' if side == 'max' else '>='} {bound:g}",
                  f"{name} does not exist for this run (bound {side} {bound:g})", ACCEPTANCE)
            continue
        ok = value <= bound if side == "max" else value >= bound
        v.add(name, ok, value, f"{'<=' if side == 'max' else '>='} {bound:g}",
              f"{name} {_fmt(value)} {'above' if side == 'max' else 'below'} its bound {bound:g}",
              ACCEPTANCE)


def _fmt(x) -> str:
    if isinstance(x, float):
        return f"{x:.4g}"
    return "-" if x is None else str(x)


def sim_verdict(cfg, m: dict, expect, what: str = "offline simulation") -> Verdict:
    """An offline run's verdict: its latched fault (or the expected one) and the bench's
    acceptance bounds; `sma-hil compare` judges each of its runs with it too."""
    from firmware_model.dbc_facts import ControllerFault
    v = Verdict(what)
    fault = ControllerFault(m["supervisor_first_fault"]).name
    if expect is not None and expect.side == "rig":
        v.add("expected_fault", False, "offline: no rig", str(expect),
              f"{expect} cannot latch offline (there is no rig MCU in sma-hil sim)")
    else:
        check_faults(v, fault, None, expect)
    if expect is None:
        check_acceptance(v, cfg.acceptance, m, cfg.shortened())
    return v
