//! The worked examples of `docs/protocol.md`: one sensor frame and the command that
//! answers it. For tests, benchmarks and firmware authors checking their encoder.

use crate::{CommandFrame, EnableFlags, Header, SensorFrame, StatusFlags};

/// Protocol.md's example sensor frame: seq 1000 at rig time 1 s, both motors enabled.
#[must_use]
pub fn example_sensor() -> (Header, SensorFrame) {
    (
        Header::sensor(1000, 1_000_000),
        SensorFrame {
            encoder_a: 12_345,
            encoder_b: -6_789,
            force_a_raw: 2_048,
            force_b_raw: 1_990,
            joint_raw: 8_192,
            status: StatusFlags::MOTOR_A_ENABLED | StatusFlags::MOTOR_B_ENABLED,
            last_command_seq: 998,
        },
    )
}

/// Protocol.md's example command frame: the host's seq 999 answering sensor frame 1000,
/// both motors enabled.
#[must_use]
pub fn example_command() -> (Header, CommandFrame) {
    (
        Header::command(999, 1_000_000),
        CommandFrame {
            answers_seq: 1000,
            torque_a_raw: -150,
            torque_b_raw: 420,
            enable: EnableFlags::BOTH,
        },
    )
}
