"""The bench file's sections: one frozen dataclass each, a field per key, its unit in its
name, its range or choices and its meaning in the field's metadata, next to the key.

Why not msgspec or pydantic: they would give typed fields and a JSON schema too, but
their errors would have to be translated back into the one line a bench engineer gets
(file, key, what is allowed), and the ranges here are the physical bounds the checks
say out loud; the types come from the annotations (``typing.get_type_hints``), so there
is no dispatch on annotation strings, and :func:`json_schema` derives a JSON Schema from
the same fields for editors (``sma-hil schema``).

Timeouts default to the DBC's receive timeouts (``RxTimeoutMs``, through the generated
``firmware_model.dbc_facts``), so the protocol document and the benches agree.
"""
from __future__ import annotations

import dataclasses
import math
import types
import functools
import typing
from dataclasses import dataclass, field
from firmware_model.dbc_facts import RX_TIMEOUT_S

MISSING = dataclasses.MISSING


def spec(default=MISSING, *, lo=None, hi=None, lo_open=False, choices=None, word=None,
         doc=""):
    """A key: its default, its range [lo, hi] (``lo_open``: lo excluded) or ``choices``,
    and ``word``: (the one string allowed instead of a number, what it means)."""
    if isinstance(default, (dict, list)):
        kind = type(default)
        return field(default_factory=lambda: kind(default), metadata={"doc": doc})
    return field(default=default, metadata={"lo": lo, "hi": hi, "lo_open": lo_open,
                                            "choices": choices, "word": word, "doc": doc})


@dataclass(frozen=True, kw_only=True)
class PlantSection:
    model: str = spec("kp_pulley", doc="plant model (registered: sma_hil.plants)")
    params: dict = spec({}, doc="the model's own parameters ([plant.params])")
    pulley_radius_m: float = spec(lo=0, lo_open=True, hi=1.0)
    inertia_kg_m2: float = spec(lo=0, lo_open=True, hi=1.0)
    viscous_friction_Nms_per_rad: float = spec(lo=0, hi=10.0)
    stiffness_N_per_m: float = spec(lo=0, lo_open=True, hi=1e7)
    contraction_force_N: float = spec(lo=0, lo_open=True, hi=1e4)
    cold_resistance_force_N: float = spec(lo=0, hi=1e4)
    stroke_rad: float = spec(lo=0, lo_open=True, hi=math.pi)
    ambient_K: float = spec(273.0, lo=0, lo_open=True, hi=400)


@dataclass(frozen=True, kw_only=True)
class ThermalSection:
    cooling_rate_per_s: float = spec(lo=0, lo_open=True, hi=1e4, doc="a of eq. (3)")
    heating_gain_K_per_J: float = spec(lo=0, lo_open=True, hi=1e6, doc="b of eq. (3)")
    temp_limit_K: float = spec(120.0, lo=0, lo_open=True, hi=400, doc="above ambient")


@dataclass(frozen=True, kw_only=True)
class HysteresisSection:
    levels: int = spec(20, lo=2, hi=200)
    t_min_K: float = spec(30.0, lo=0, hi=400)
    t_max_K: float = spec(100.0, lo=0, lo_open=True, hi=400)
    linear_per_K: float = spec(2.5e-4, lo=0, lo_open=True, hi=0.1)
    weights: str = spec("gaussian", doc='"gaussian" or a .csv/.npy file relative to the bench file')
    heat_center_K: float = spec(73.0, lo=0, hi=400)
    cool_center_K: float = spec(47.0, lo=0, hi=400)
    sigma_K: float = spec(3.0, lo=0, lo_open=True, hi=100)


@dataclass(frozen=True, kw_only=True)
class HeaterSection:
    max_power_W: float = spec(lo=0, lo_open=True, hi=1e4)


@dataclass(frozen=True, kw_only=True)
class SensorSection:
    counts_per_rev: int = spec(65536, lo=4, hi=1 << 24)
    rate_filter_Hz: float = spec(300.0, lo=0, lo_open=True, hi=1e5)
    angle_noise_deg: float = spec(0.0, lo=0, hi=10)
    seed: int = spec(1, lo=0, hi=2 ** 32 - 1)


@dataclass(frozen=True, kw_only=True)
class ControllerSection:
    law: str = spec("paper", doc="control law (registered: sma_hil.control_laws)")
    params: dict = spec({}, doc="the law's own parameters ([controller.params])")
    rate_Hz: float = spec(1000.0, lo=1, hi=1e5)
    max_angle_deg: float = spec(17.0, lo=0, lo_open=True, hi=180, doc="N1")
    max_rate_deg_s: float | str = spec(
        "rig", lo=0, lo_open=True, word=("rig", "the bound the rig's mechanics allow, docs/model.md"),
        doc='N2: "rig" (the largest rate the rig\'s mechanics allow, docs/model.md) or a '
            'number [deg/s]')
    # the paper's law (controller.law = "paper"): required by it, unused by other laws
    lambda_per_s: float | None = spec(None, lo=0, lo_open=True, hi=1e5)
    epsilon_rad_s: float | None = spec(None, lo=0, lo_open=True, hi=1e5,
                                       doc="boundary layer of (19); or give proportional_band_deg")
    proportional_band_deg: float | None = spec(
        None, lo=0, lo_open=True, hi=90, doc="sizes epsilon: the position error at rest at which "
        "the heater reaches full power (docs/model.md)")
    U: float | str = spec("design", lo=0, lo_open=True, hi=1e6, word=("design", "eqs. 20-21"),
                          doc='"design" (eqs. 20-21) or a number in (0, 1e6]')
    mu_margin: float = spec(0.1, lo=0, hi=1e3)
    kp_W: float | None = spec(None, lo=0, hi=1e6)
    kd_W_s: float | None = spec(None, lo=0, hi=1e6)
    deriv_cutoff_Hz: float = spec(100.0, lo=0, lo_open=True, hi=1e5)
    friction_uncertainty: float = spec(0.5, lo=0, hi=100, doc="alpha_M = alpha (1 + this)")
    disturbance_bound_N: float = spec(3.0, lo=0, hi=1e4, doc="Gamma / r")
    allow_condition_31_violation: bool = spec(False)


@dataclass(frozen=True, kw_only=True)
class ScenarioSection:
    kind: str = spec(choices=("setpoint", "sine"))
    setpoint_deg: float = spec(14.3, lo=-90, hi=90)
    offset_deg: float = spec(0.0, lo=-90, hi=90)
    amplitude_deg: float = spec(0.0, lo=0, hi=90)
    freq_Hz: float = spec(0.0, lo=0, hi=1e3)
    duration_s: float = spec(0.3, lo=0, lo_open=True, hi=1e6)
    disturbance: list = spec([], doc="[[start_s, end_s, force_N], ...]")


@dataclass(frozen=True, kw_only=True)
class SimSection:
    plant_dt_s: float = spec(1e-5, lo=0, lo_open=True, hi=0.01)
    # 0.2 ms: the bridge's report -> command as its rig sees it (sma-hil run virtual_rig,
    # round trip p50 177-253 us over three 5 s runs, docs/model.md) and the lock-step
    # runner's transport (2 x 100 us), so offline figures are the bridge's by default
    actuation_delay_s: float = spec(2e-4, lo=0, hi=0.01, doc=(
        "offline: the previous duties stay on this long into each tick before the new ones "
        "apply (a rig applies a command when it arrives; default: the bridge's round trip); "
        "a whole number of plant steps, any number of controller periods; 0: at once"))
    # a rig that is not the one its firmware was designed for: the claims map's robust
    # figures (docs/model.md) take the worst over rigs a few % off
    rig_cooling_rate_factor: float = spec(1.0, lo=0.5, hi=2.0, doc=(
        "offline: the simulated wires cool at thermal.cooling_rate_per_s times this; the "
        "firmware (design, supervisor) keeps the bench's value"))
    rig_stiffness_factor: float = spec(1.0, lo=0.5, hi=2.0, doc=(
        "offline: the simulated spring is plant.stiffness_N_per_m times this; the firmware "
        "keeps the bench's value"))
    rig_power_factor: float = spec(1.0, lo=0.5, hi=2.0, doc=(
        "offline: a duty of 1 heats the simulated wire with heater.max_power_W times this; "
        "the firmware keeps the bench's value (it commands duties for that power)"))


@dataclass(frozen=True, kw_only=True)
class RigSection:
    """The rig's microcontroller (the virtual rig plays it): its rate and its own safety."""
    rate_Hz: float = spec(1000.0, lo=1, hi=1e5)
    command_timeout_s: float = spec(RX_TIMEOUT_S["HeaterCommand"], lo=0, lo_open=True, hi=10,
                                    doc="no valid HeaterCommand this long: heaters off, latched")
    status_period_s: float = spec(0.01, lo=0, lo_open=True, hi=10)
    counter_tolerance: int = spec(1, lo=0, hi=14, doc="lost frames tolerated (E2E)")
    ctrl_status_timeout_s: float = spec(RX_TIMEOUT_S["ControllerStatus"], lo=0, lo_open=True,
                                        hi=10, doc="no ControllerStatus this long: latched")
    max_command_age_s: float = spec(0.005, lo=0, lo_open=True, hi=1,
                                    doc="a heating command answering an older report is refused")
    clock_skew_ppm: float = spec(0.0, lo=-1000, hi=1000,
                                 doc="the virtual rig's crystal against this machine's clock")
    implementation: str = spec("python", choices=("python", "c-sil"), doc=(
        '"python": the virtual rig (hil/nodes/rig.py); "c-sil": the C rig firmware '
        "(rig_firmware/, built on first use) with the same simulated hardware on its pins "
        '(docs/firmware.md, "Running your firmware against the bridge")'))


@dataclass(frozen=True, kw_only=True)
class RunnerSection:
    """The controller bridge's real-time loop."""
    watchdog_s: float = spec(RX_TIMEOUT_S["EncoderReport"], lo=0, lo_open=True, hi=10,
                             doc="no fresh report this long: ENCODER_TIMEOUT, heaters off")
    counter_tolerance: int = spec(1, lo=0, hi=14)
    priority: int = spec(80, lo=0, hi=99, doc="SCHED_FIFO priority when permitted; 0: don't")
    cpu: int = spec(-1, lo=-1, hi=1023, doc="pin the loop to this CPU; -1: don't")
    rig_cpu: int = spec(-1, lo=-1, hi=1023, doc="the virtual rig process's CPU; -1: don't")
    lock_memory: bool = spec(True)
    spin_us: float = spec(0.0, lo=0, hi=200, doc="sleep until deadline - spin, then spin")


@dataclass(frozen=True, kw_only=True)
class SafetySection:
    """The firmware supervisor's thresholds (firmware_model/supervisor.py, docs/safety.md).
    The staleness limit is runner.watchdog_s; N1, N2 are controller.max_angle_deg/_rate."""
    e2e_error_tolerance: int = spec(3, lo=0, hi=255, doc="rejected frames allowed in the window")
    e2e_window_s: float = spec(0.1, lo=0, lo_open=True, hi=100)
    derate_start_K: float = spec(100.0, lo=0, lo_open=True, hi=400,
                                 doc="above ambient; 0 duty at thermal.temp_limit_K")
    max_duty_slew_per_s: float = spec(1000.0, lo=0, lo_open=True, hi=1e9)
    rig_status_timeout_s: float = spec(RX_TIMEOUT_S["RigStatus"], lo=0, lo_open=True, hi=10,
                                       doc="no RigStatus this long: RIG_STATUS_TIMEOUT")


@dataclass(frozen=True, kw_only=True)
class ReferenceSection:
    """Where the controller's reference comes from (docs/protocol.md, "Reference from the
    bus"): the scenario, or Reference frames; the limits are the law's design bounds."""
    source: str = spec("scenario", choices=("scenario", "bus"),
                       doc='"scenario": [scenario]; "bus": Reference frames (0x160)')
    timeout_s: float = spec(RX_TIMEOUT_S["Reference"], lo=0, lo_open=True, hi=10,
                            doc="a frame is fresh this long; then on_stale")
    on_stale: str = spec("ramp", choices=("ramp", "latch"),
                         doc='"ramp" to safe_angle_deg, or "latch" REFERENCE_TIMEOUT')
    safe_angle_deg: float = spec(0.0, lo=-90, hi=90, doc="where a stale reference ramps to")
    ramp_deg_s: float = spec(10.0, lo=0, lo_open=True, hi=1e5, doc="the ramp's rate")
    max_angle_deg: float = spec(15.0, lo=0, lo_open=True, hi=90,
                                doc="M1: frames asking more are refused")
    max_rate_deg_s: float = spec(500.0, lo=0, lo_open=True, hi=1e5,
                                 doc="M2: frames asking more are refused")
    max_accel_deg_s2: float = spec(30000.0, lo=0, hi=1e7,
                                   doc="M3: the acceleration feed-forward is clamped to it")


SECTIONS = {"plant": PlantSection, "thermal": ThermalSection, "hysteresis": HysteresisSection,
            "heater": HeaterSection, "sensor": SensorSection, "controller": ControllerSection,
            "scenario": ScenarioSection, "sim": SimSection, "rig": RigSection,
            "runner": RunnerSection, "safety": SafetySection, "reference": ReferenceSection}


@functools.cache
def kinds(cls) -> dict[str, tuple[type, ...]]:
    """Each field's accepted Python types (from its annotation; None for optional).
    Cached: the sections are fixed, and resolving annotations was most of a load."""
    out = {}
    for name, t in typing.get_type_hints(cls).items():
        union = typing.get_origin(t) in (typing.Union, types.UnionType)
        out[name] = typing.get_args(t) if union else (t,)
    return out


def json_schema() -> dict:
    """A JSON Schema (draft 2020-12) of a bench file, from the same fields."""
    names = {float: "number", int: "integer", str: "string", bool: "boolean", list: "array",
             dict: "object", type(None): "null"}
    props = {}
    for sec, cls in SECTIONS.items():
        fprops, required = {}, []
        ks = kinds(cls)
        for f in dataclasses.fields(cls):
            md, p = f.metadata, {"type": [names[k] for k in ks[f.name]]}
            if md.get("lo") is not None:
                p["exclusiveMinimum" if md.get("lo_open") else "minimum"] = md["lo"]
            if md.get("hi") is not None:
                p["maximum"] = md["hi"]
            if md.get("choices"):
                p["enum"] = list(md["choices"])
            if md.get("doc"):
                p["description"] = md["doc"]
            if f.default is not MISSING:
                p["default"] = f.default
            elif f.default_factory is MISSING:
                required.append(f.name)
            fprops[f.name] = p
        props[sec] = {"type": "object", "properties": fprops, "required": required,
                      "additionalProperties": False}
    props.update({"description": {"type": "string"}, "bus": {"type": "object"},
                  "faults": {"type": "array", "items": {"type": "object"}},
                  "acceptance": {"type": "object", "additionalProperties": {"type": "number"}}})
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "sma-hil bench file", "type": "object", "properties": props,
            "additionalProperties": False, "required": ["plant", "thermal", "heater", "scenario"]}

