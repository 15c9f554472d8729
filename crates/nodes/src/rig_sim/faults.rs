//! Fault injection over the bus: [`SimFault`] requests checked field by field and each
//! id applied once.

#[allow(clippy::wildcard_imports)]
use super::*;
use vsj_sim::{Fault, FaultError};

/// How often the loop looks for fault requests, us of rig time (off the hot path: one
/// non-blocking receive every few frames).
pub(super) const FAULT_POLL_US: u64 = 5_000;

/// How many recent request ids are remembered to apply each once.
const REMEMBERED_IDS: usize = 64;

/// Why a fault request was not applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub(super) enum FaultRequestError {
    /// Id 0 is not a request.
    #[error("request id 0")]
    ZeroId,
    /// Not one of the kinds [`SimFault`] defines.
    #[error("unknown fault kind {0}")]
    UnknownKind(u32),
    /// The reserved field is not zero.
    #[error("reserved field is {0}, not 0")]
    Reserved(u32),
    /// A sensor fault's duration is out of range.
    #[error(transparent)]
    Duration(#[from] FaultError),
}

/// The fault a request asks for.
pub(super) fn decode(req: &SimFault) -> Result<Fault, FaultRequestError> {
    if req.id == 0 {
        return Err(FaultRequestError::ZeroId);
    }
    if req.reserved != 0 {
        return Err(FaultRequestError::Reserved(req.reserved));
    }
    Ok(match req.kind {
        SimFault::SENSOR => Fault::sensor(req.duration_us)?,
        SimFault::ESTOP_PRESS => Fault::EstopPress,
        SimFault::ESTOP_RELEASE => Fault::EstopRelease,
        SimFault::RESTART => Fault::Restart,
        other => return Err(FaultRequestError::UnknownKind(other)),
    })
}

/// Takes requests in, once per id.
#[derive(Debug, Default)]
pub(super) struct FaultIntake {
    seen: VecDeque<u64>,
}

impl FaultIntake {
    /// `None` for an id already taken; else the fault, or why it is refused.
    pub(super) fn accept(&mut self, req: &SimFault) -> Option<Result<Fault, FaultRequestError>> {
        if req.id != 0 {
            if self.seen.contains(&req.id) {
                return None;
            }
            if self.seen.len() == REMEMBERED_IDS {
                self.seen.pop_front();
            }
            self.seen.push_back(req.id);
        }
        Some(decode(req))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(id: u64, kind: u32, duration_us: u64) -> SimFault {
        SimFault {
            id,
            kind,
            reserved: 0,
            duration_us,
        }
    }

    #[test]
    fn requests_are_checked_and_each_id_applies_once() {
        let mut intake = FaultIntake::default();
        assert_eq!(
            intake.accept(&req(7, SimFault::SENSOR, 550_000)),
            Some(Ok(Fault::Sensor { duration_us: 550_000 }))
        );
        assert_eq!(intake.accept(&req(7, SimFault::SENSOR, 550_000)), None, "repeated id");
        assert_eq!(
            intake.accept(&req(8, SimFault::ESTOP_PRESS, 0)),
            Some(Ok(Fault::EstopPress))
        );
        assert_eq!(
            intake.accept(&req(9, SimFault::ESTOP_RELEASE, 0)),
            Some(Ok(Fault::EstopRelease))
        );
        assert_eq!(intake.accept(&req(10, SimFault::RESTART, 0)), Some(Ok(Fault::Restart)));
        assert_eq!(
            intake.accept(&req(11, 99, 0)),
            Some(Err(FaultRequestError::UnknownKind(99)))
        );
        assert!(matches!(
            intake.accept(&req(12, SimFault::SENSOR, 0)),
            Some(Err(FaultRequestError::Duration(_)))
        ));
        assert!(matches!(
            intake.accept(&req(13, SimFault::SENSOR, 61_000_000)),
            Some(Err(FaultRequestError::Duration(_)))
        ));
        assert_eq!(
            intake.accept(&req(0, SimFault::RESTART, 0)),
            Some(Err(FaultRequestError::ZeroId))
        );
        let mut bad = req(14, SimFault::RESTART, 0);
        bad.reserved = 3;
        assert_eq!(intake.accept(&bad), Some(Err(FaultRequestError::Reserved(3))));
        // Only the most recent ids are remembered.
        for id in 100..100 + REMEMBERED_IDS as u64 {
            assert!(intake.accept(&req(id, SimFault::RESTART, 0)).is_some());
        }
        assert!(
            intake.accept(&req(7, SimFault::RESTART, 0)).is_some(),
            "forgotten by now"
        );
    }
}
