"""vsj's bus types, topics and instance config for iceoryx2's Python package.

ctypes mirrors of every sample type vsj publishes (crates/bus/src/types/*), field by
field in the Rust order, each with the ``type_name()`` iceoryx2 compares with the Rust
``#[type_name(...)]``; every topic's service name and QoS (crates/bus/src/topic.rs,
``Topic::qos``); and :func:`instance_config`, the iceoryx2 config of a vsj instance.

A Rust test (crates/bus/tests/python_layout.rs) runs ``python3 vsj_types.py
--layout-json`` and compares sizes, alignments, type names, field names and offsets
with the Rust types, so this file and the Rust types cannot drift apart.

Units are SI (angles rad, torques N m, forces N, stiffness N m/rad); times are
nanoseconds of the host's CLOCK_MONOTONIC unless a field says otherwise. See
docs/data.md for the topics and docs/architecture.md for what each field means.

Example (python/examples/subscribe.py is the full version)::

    import iceoryx2 as iox2
    import vsj_types as vsj

    node = iox2.NodeBuilder.new().config(vsj.instance_config("default")).create(
        iox2.ServiceType.Ipc)
    service = vsj.open_topic(node, "sensors")      # open(), never open_or_create()
    subscriber = service.subscriber_builder().buffer_size(1024).create()
"""

from __future__ import annotations

import ctypes
import json
import os
import sys
from dataclasses import asdict, dataclass
from typing import Dict, List, Type

u8 = ctypes.c_uint8
u32 = ctypes.c_uint32
i32 = ctypes.c_int32
u64 = ctypes.c_uint64
f64 = ctypes.c_double


class _Payload(ctypes.Structure):
    """Base of the mirrors: ``type_name()`` and a dict of the named fields."""

    _type_name = ""

    @classmethod
    def type_name(cls) -> str:
        """The iceoryx2 type name, equal to the Rust ``#[type_name(...)]``."""
        return cls._type_name

    def to_dict(self) -> Dict[str, object]:
        """The fields as plain Python values (``reserved*`` fields left out, byte
        arrays holding text decoded up to the first NUL)."""
        out: Dict[str, object] = {}
        for name, ctype in self._fields_:
            if name.startswith("reserved"):
                continue
            value = getattr(self, name)
            if isinstance(value, _Payload):
                value = value.to_dict()
            elif isinstance(value, ctypes.Array):
                if getattr(ctype, "_type_", None) is u8:
                    value = bytes(value).split(b"\0", 1)[0].decode("utf-8", "replace")
                else:
                    value = [v.to_dict() if isinstance(v, _Payload) else v for v in value]
            out[name] = value
        return out


# --- cycle.rs -------------------------------------------------------------------------


class SensorSample(_Payload):
    """One rig sensor frame in SI units, published by vsj-io once per rig cycle."""

    _type_name = "vsj::SensorSampleV2"
    _fields_ = [
        ("seq", u64),  # frame sequence number from the rig
        ("rig_time_us", u64),  # rig clock, us since rig power-up
        ("host_rx_ns", u64),  # host CLOCK_MONOTONIC when decoded, ns
        ("theta_a", f64),  # motor A angle, rad
        ("theta_b", f64),  # motor B angle, rad
        ("omega_a", f64),  # motor A velocity, rad/s
        ("omega_b", f64),  # motor B velocity, rad/s
        ("force_a", f64),  # string force A, N
        ("force_b", f64),  # string force B, N
        ("theta_j", f64),  # joint angle, rad
        ("omega_j", f64),  # joint velocity, rad/s
        ("torque_a", f64),  # torque sent to motor A in the previous cycle, N m
        ("torque_b", f64),  # torque sent to motor B in the previous cycle, N m
        ("controller_id", u64),  # controller vsj-io obeys (0: none)
        ("rig_flags", u32),  # rig status bits as sent (vsj-wire)
        ("io_flags", u32),  # vsj-io state bits (constants below)
    ]
    HOLD_ACTIVE = 1 << 0
    MOTORS_ENABLED = 1 << 1
    CONTROLLER_LOST = 1 << 2
    TORQUE_CLAMPED = 1 << 3
    SENSOR_INVALID = 1 << 4
    REENABLING = 1 << 5
    MOTORS_HELD_OFF = 1 << 6
    STALE = 1 << 7


class TorqueCommand(_Payload):
    """Motor torques a controller requests for one cycle."""

    _type_name = "vsj::TorqueCommandV1"
    _fields_ = [
        ("seq", u64),  # the SensorSample.seq answered
        ("controller_id", u64),
        ("torque_a", f64),  # N m
        ("torque_b", f64),  # N m
        ("sent_ns", u64),
    ]


class MotorReference(_Payload):
    """vsj-inverter's motor references and feed-forward torques."""

    _type_name = "vsj::MotorReferenceV1"
    _fields_ = [
        ("seq", u64),
        ("stamp_ns", u64),
        ("setpoint_id", u64),
        ("theta_a_ref", f64),  # rad
        ("theta_b_ref", f64),  # rad
        ("omega_a_ref", f64),  # rad/s
        ("omega_b_ref", f64),  # rad/s
        ("tau_ff_a", f64),  # N m
        ("tau_ff_b", f64),  # N m
    ]


class CycleTiming(_Payload):
    """vsj-io's timing of one control cycle (all CLOCK_MONOTONIC ns)."""

    _type_name = "vsj::CycleTimingV2"
    _fields_ = [
        ("seq", u64),
        ("rx_ns", u64),
        ("published_ns", u64),
        ("command_ns", u64),  # 0: no command in time
        ("encoded_ns", u64),
        ("tx_ns", u64),
        ("missed", u8),
        ("hold", u8),
        ("reserved", u8 * 6),
    ]


# --- setpoint.rs ----------------------------------------------------------------------


class JointSetpoint(_Payload):
    """A requested joint angle and stiffness."""

    _type_name = "vsj::JointSetpointV1"
    _fields_ = [
        ("id", u64),
        ("theta_j", f64),  # rad
        ("stiffness", f64),  # N m/rad
        ("tau_e", f64),  # expected external torque, N m
        ("stamp_ns", u64),
    ]


class SetpointStatus(_Payload):
    """vsj-inverter's verdict on a JointSetpoint."""

    _type_name = "vsj::SetpointStatusV1"
    _fields_ = [
        ("setpoint_id", u64),
        ("stamp_ns", u64),
        ("feasible_min", f64),  # N m/rad
        ("feasible_max", f64),  # N m/rad
        ("active_theta_j", f64),  # rad
        ("active_stiffness", f64),  # N m/rad
        ("reason", u32),  # SetpointReason code
        ("accepted", u8),
        ("reserved", u8 * 3),
    ]


# --- estimate.rs ----------------------------------------------------------------------


class StiffnessEstimate(_Payload):
    """vsj-estimator's joint stiffness estimates, N m/rad."""

    _type_name = "vsj::StiffnessEstimateV2"
    _fields_ = [
        ("seq", u64),
        ("stamp_ns", u64),
        ("theta_j", f64),
        ("force_model", f64),
        ("position_model", f64),
        ("online", f64),
        ("force_model_std", f64),  # 1 sigma from the sensors' noise, N m/rad
        ("position_model_std", f64),
        ("online_std", f64),  # the fit's standard error; 0 when there is no fit
        ("valid", u32),  # FORCE_MODEL_VALID | POSITION_MODEL_VALID | ONLINE_VALID
        ("online_state", u8),  # ONLINE_FILLING, ONLINE_OK, ...
        ("reserved", u8 * 3),
    ]
    FORCE_MODEL_VALID = 1 << 0
    POSITION_MODEL_VALID = 1 << 1
    ONLINE_VALID = 1 << 2
    ONLINE_FILLING = 0
    ONLINE_OK = 1
    ONLINE_MOTORS_MOVING = 2
    ONLINE_RANGE_TOO_WIDE = 3
    ONLINE_NOT_EXCITED = 4


class SimTruth(_Payload):
    """The rig simulator's ground truth (never used for control)."""

    _type_name = "vsj::SimTruthV2"
    _fields_ = [
        ("seq", u64),
        ("rig_time_us", u64),
        ("sent_ns", u64),
        ("theta_j", f64),
        ("omega_j", f64),
        ("stiffness", f64),
        ("damping", f64),
        ("theta_a", f64),
        ("theta_b", f64),
        ("omega_a", f64),
        ("omega_b", f64),
        ("torque_a", f64),
        ("torque_b", f64),
        ("tau_e", f64),
        ("motors_enabled", u8),
        ("watchdog_tripped", u8),
        ("reserved", u8 * 6),
    ]


class ExternalTorque(_Payload):
    """An external torque on the simulated link, N m."""

    _type_name = "vsj::ExternalTorqueV1"
    _fields_ = [
        ("stamp_ns", u64),
        ("tau_e", f64),
    ]


class SimFault(_Payload):
    """A fault for the rig simulator to inject (`vsj fault`)."""

    _type_name = "vsj::SimFaultV1"
    _fields_ = [
        ("id", u64),
        ("kind", u32),  # SENSOR, ESTOP_PRESS, ESTOP_RELEASE, RESTART
        ("reserved", u32),
        ("duration_us", u64),
    ]
    SENSOR = 1
    ESTOP_PRESS = 2
    ESTOP_RELEASE = 3
    RESTART = 4


# --- health.rs ------------------------------------------------------------------------


class IoStatus(_Payload):
    """vsj-io's counters and link state, a few times per second."""

    _type_name = "vsj::IoStatusV2"
    _fields_ = [
        ("stamp_ns", u64),
        ("frames_ok", u64),
        ("crc_errors", u64),
        ("resyncs", u64),
        ("decode_errors", u64),
        ("deadline_misses", u64),
        ("cycles", u64),
        ("active_controller_id", u64),
        ("latency_p50_ns", u64),
        ("latency_p99_ns", u64),
        ("rate_hz", f64),
        ("hold_active", u8),
        ("port_state", u8),  # PortState code
        ("safety", u8),  # SafetyState code
        ("reserved", u8 * 5),
        ("seq_gaps", u64),
        ("rx_errors", u64),
        ("commands_rejected", u64),
        ("stale_frames", u64),
        ("late_answers", u64),
        ("rig_restarts", u64),
        ("last_frame_ns", u64),
        ("rig_flags", u32),
        ("reserved2", u32),
        ("expected_rate_hz", f64),
    ]


class WaitReport(_Payload):
    """A process's main wait, inside Health (no topic of its own)."""

    _type_name = "vsj_bus::types::health::WaitReport"
    _fields_ = [
        ("mode", u8),
        ("reserved", u8 * 7),
        ("items", u64),
        ("caught_polling", u64),
        ("fallbacks", u64),
        ("spin_ns", u64),
        ("timed_sleeps", u64),
        ("lateness_ns", u64),
        ("lead_ns", u32),
        ("jitter_ns", u32),
    ]


class Health(_Payload):
    """Liveness and state of one process."""

    _type_name = "vsj::HealthV2"
    _fields_ = [
        ("name", u8 * 32),  # UTF-8, NUL-padded
        ("pid", u32),
        ("state", u8),  # HealthState code
        ("reserved", u8 * 3),
        ("cycles", u64),
        ("stamp_ns", u64),
        ("controller_id", u64),
        ("wait", WaitReport),
    ]


# --- process.rs -----------------------------------------------------------------------

PROCESS_NAME_LEN = 32
MAX_PROCESSES = 16


class ProcessEntry(_Payload):
    """One process of the launcher's table (no topic of its own)."""

    _type_name = "vsj::ProcessEntryV1"
    _fields_ = [
        ("name", u8 * PROCESS_NAME_LEN),
        ("pid", u32),
        ("restarts", u32),
        ("last_exit", i32),
        ("state", u8),  # ProcessState code
        ("role", u8),  # ProcessRole code
        ("last_exit_kind", u8),  # ExitKind code
        ("health", u8),  # HealthState code, 0xff: none
        ("started_ns", u64),
    ]


class ProcessTable(_Payload):
    """The launcher's process table; ``count`` entries are valid."""

    _type_name = "vsj::ProcessTableV1"
    _fields_ = [
        ("stamp_ns", u64),
        ("launcher_pid", u32),
        ("count", u32),
        ("entries", ProcessEntry * MAX_PROCESSES),
    ]

    def processes(self) -> List[ProcessEntry]:
        """The valid entries."""
        return list(self.entries[: min(self.count, MAX_PROCESSES)])


# --- swap.rs --------------------------------------------------------------------------

SWAP_TEXT_LEN = 512


class SwapRequest(_Payload):
    """A controller swap request to the launcher (`vsj swap`)."""

    _type_name = "vsj::SwapRequestV1"
    _fields_ = [
        ("id", u64),
        ("stamp_ns", u64),
        ("process", u8 * 32),
        ("mode", u32),  # SAME_PROGRAM or COMMAND
        ("text_len", u32),
        ("text", u8 * SWAP_TEXT_LEN),
    ]
    SAME_PROGRAM = 0
    COMMAND = 1


class SwapStatus(_Payload):
    """The launcher's progress on a swap."""

    _type_name = "vsj::SwapStatusV1"
    _fields_ = [
        ("request_id", u64),
        ("stamp_ns", u64),
        ("new_controller_id", u64),
        ("switched_at_seq", u64),
        ("new_pid", u32),
        ("old_pid", u32),
        ("stage", u32),  # SwapStage code
        ("message_len", u32),
        ("message", u8 * 192),
    ]


# --- topics ---------------------------------------------------------------------------

MAX_NODES = 32
STREAM_BUFFER = 1024
STATE_BUFFER = 64


@dataclass(frozen=True)
class Qos:
    """A topic's QoS, as every vsj process creates it (``Topic::qos`` in Rust)."""

    max_publishers: int
    max_subscribers: int
    max_nodes: int
    subscriber_max_buffer_size: int
    subscriber_max_borrowed_samples: int
    history_size: int
    enable_safe_overflow: bool
    max_listeners: int
    max_notifiers: int


def _stream(max_publishers: int) -> Qos:
    return Qos(max_publishers, 16, MAX_NODES, STREAM_BUFFER, 2, 0, True, 16, MAX_NODES)


def _state(max_publishers: int, history_size: int = 1) -> Qos:
    return Qos(max_publishers, 16, MAX_NODES, STATE_BUFFER, 2, history_size, True, 16, MAX_NODES)


@dataclass(frozen=True)
class Topic:
    """A vsj topic: its short name, iceoryx2 service name, payload type and QoS."""

    name: str
    payload: Type[_Payload]
    qos: Qos

    @property
    def service_name(self) -> str:
        """The iceoryx2 service name, ``vsj/<topic>`` (the same in every instance)."""
        return f"vsj/{self.name}"


# In the order of `Topic::ALL`.
TOPICS: Dict[str, Topic] = {
    t.name: t
    for t in [
        Topic("sensors", SensorSample, _stream(4)),
        Topic("torque", TorqueCommand, _stream(8)),
        Topic("reference", MotorReference, _stream(4)),
        Topic("setpoint", JointSetpoint, _state(8)),
        Topic("setpoint-status", SetpointStatus, _state(4)),
        Topic("stiffness", StiffnessEstimate, _stream(4)),
        Topic("io-status", IoStatus, _state(4)),
        Topic("sim-truth", SimTruth, _stream(4)),
        Topic("health", Health, _state(MAX_NODES)),
        Topic("external-torque", ExternalTorque, _state(4)),
        Topic("processes", ProcessTable, _state(4)),
        Topic("cycle-timing", CycleTiming, _stream(4)),
        Topic("swap-request", SwapRequest, _state(8, history_size=0)),
        Topic("swap-status", SwapStatus, _state(4)),
        Topic("sim-fault", SimFault, _state(8, history_size=0)),
    ]
}

# Types that travel only inside another type.
NESTED: List[Type[_Payload]] = [WaitReport, ProcessEntry]

# --- instances ------------------------------------------------------------------------

DEFAULT_INSTANCE = "default"
ROOT_BASE = "/tmp/vsj-iox2"
RUNTIME_BASE = "/tmp/vsj-run"


def instance_name(instance: str | None = None) -> str:
    """``instance``, else ``$VSJ_INSTANCE``, else ``"default"`` (as vsj's ``--instance``)."""
    name = instance or os.environ.get("VSJ_INSTANCE") or DEFAULT_INSTANCE
    if not (1 <= len(name) <= 32) or not all(c.isascii() and (c.isalnum() or c == "-") for c in name):
        raise ValueError(f"instance name {name!r}: 1 to 32 characters of A-Z, a-z, 0-9 and '-'")
    return name


def prefix(instance: str | None = None) -> str:
    """The iceoryx2 ``global.prefix`` of an instance: ``vsj_<instance>_``."""
    return f"vsj_{instance_name(instance)}_"


def root_path(instance: str | None = None) -> str:
    """The iceoryx2 ``global.root-path`` of an instance: ``/tmp/vsj-iox2/<instance>/``."""
    return f"{ROOT_BASE}/{instance_name(instance)}/"


def config_path(instance: str | None = None) -> str:
    """Where ``vsj up`` writes the instance's iceoryx2 config:
    ``/tmp/vsj-run/<instance>/config/iceoryx2.toml``."""
    return os.path.join(RUNTIME_BASE, instance_name(instance), "config", "iceoryx2.toml")


def instance_config(instance: str | None = None):
    """The iceoryx2 config of a vsj instance, for ``NodeBuilder.config(...)``.

    Loads the file ``vsj up`` wrote (:func:`config_path`) when it exists; otherwise
    builds the same config from iceoryx2's defaults with the instance's prefix and root
    path (what every vsj process uses).
    """
    import iceoryx2 as iox2

    path = config_path(instance)
    if os.path.exists(path):
        return iox2.config.from_file(iox2.FilePath.new(path))
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(prefix(instance))
    config.global_cfg.root_path = iox2.Path.new(root_path(instance))
    return config


def open_topic(node, topic: str):
    """Opens a vsj topic's publish-subscribe service on ``node``: the port factory.

    Uses ``open()``, never ``open_or_create()``: a client that creates a vsj topic with
    other QoS first would stop ``vsj up`` from starting (docs/data.md). Raises
    iceoryx2's ``PublishSubscribeOpenError`` (``DoesNotExist``: the stack is not up).
    """
    import iceoryx2 as iox2

    t = TOPICS[topic]
    return (
        node.service_builder(iox2.ServiceName.new(t.service_name))
        .publish_subscribe(t.payload)
        .open()
    )


# --- layout dump for the Rust drift test ----------------------------------------------


def _layout(cls: Type[_Payload]) -> Dict[str, object]:
    fields = []
    for name, ctype in cls._fields_:
        fields.append({"name": name, "offset": getattr(cls, name).offset, "size": ctypes.sizeof(ctype)})
    return {
        "type_name": cls.type_name(),
        "size": ctypes.sizeof(cls),
        "align": ctypes.alignment(cls),
        "fields": fields,
    }


def layout() -> Dict[str, object]:
    """Every mirror's size, alignment, type name and field offsets, and every topic's
    service name, payload type and QoS."""
    types = {t.payload.__name__: _layout(t.payload) for t in TOPICS.values()}
    types.update({cls.__name__: _layout(cls) for cls in NESTED})
    topics = {
        t.name: {"service_name": t.service_name, "payload": t.payload.__name__, "qos": asdict(t.qos)}
        for t in TOPICS.values()
    }
    return {"types": types, "topics": topics}


if __name__ == "__main__":
    if sys.argv[1:] == ["--layout-json"]:
        print(json.dumps(layout(), indent=1))
    else:
        print(f"usage: {sys.argv[0]} --layout-json", file=sys.stderr)
        sys.exit(2)
