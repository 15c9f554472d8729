//! Clients of the stack's request topics: send a request, wait for the answer that
//! carries its id, give up at a deadline. One implementation of that protocol
//! ([`RequestClient`]) and one typed client per service: [`SetpointClient`] (the
//! inverter's setpoints) and [`SwapClient`] (the launcher's controller swaps). `vsj
//! setpoint`, `vsj swap` and the dashboard use them.
//!
//! ```no_run
//! use core::time::Duration;
//! use vsj_bus::client::SetpointClient;
//! use vsj_bus::{Bus, Instance};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let instance = Instance::from_env_or(None)?;
//! let bus = Bus::open(&instance, "my-tool")?;
//! let setpoints = SetpointClient::new(&bus)?;
//! let answer = setpoints.send(0.2, 8.0, 0.0, Duration::from_secs(2))?;
//! println!("accepted: {}", answer.is_accepted());
//! # Ok(()) }
//! ```

use core::time::Duration;

use crate::bus::{Bus, Publisher, Subscriber, sleep_unless_stopped};
use crate::codes::SwapStage;
use crate::error::{PortError, PublishError, ReceiveError};
use crate::time::monotonic_ns;
use crate::topic::Instance;
use crate::topic::Message;
use crate::types::{JointSetpoint, SetpointStatus, SwapRequest, SwapStatus};
use crate::wait::WaitOutcome;

/// How often a client looks for its answer.
const POLL: Duration = Duration::from_millis(5);

/// Why a request got no answer.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// Nobody subscribes to the request topic: the service is not running.
    #[error("no {service} is running in instance `{instance}` (is the stack up? `vsj up`)")]
    NoService {
        /// Who answers the requests (`inverter`, `launcher`).
        service: &'static str,
        /// The instance asked.
        instance: String,
    },
    /// The request was delivered but no final answer came in time.
    #[error("the {service} did not answer within {:.1} s", timeout.as_secs_f64())]
    Timeout {
        /// Who answers the requests.
        service: &'static str,
        /// How long the client waited.
        timeout: Duration,
    },
    /// SIGINT/SIGTERM arrived while waiting.
    #[error("interrupted while waiting for the {service}")]
    Interrupted {
        /// Who answers the requests.
        service: &'static str,
    },
    /// The service answered that the request failed (a swap's `FAILED` stage).
    #[error("{0}")]
    Failed(String),
    /// The request does not fit its sample (a name or command too long).
    #[error("{0}")]
    BadRequest(String),
    /// A port could not be created.
    #[error(transparent)]
    Port(#[from] PortError),
    /// Publishing the request failed.
    #[error(transparent)]
    Publish(#[from] PublishError),
    /// Reading the answers failed.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
}

/// The request/answer protocol over a pair of topics: `Req` out, `Ans` back, matched
/// by an id the caller puts in both.
#[derive(Debug)]
pub struct RequestClient<Req: Message, Ans: Message> {
    instance: Instance,
    service: &'static str,
    requests: Publisher<Req>,
    answers: Subscriber<Ans>,
    /// Whether SIGINT/SIGTERM ends a wait (the default).
    stop_on_shutdown: bool,
}

impl<Req: Message, Ans: Message> RequestClient<Req, Ans> {
    /// The ports on `bus`; `service` names who answers, for errors.
    ///
    /// # Errors
    /// [`ClientError::Port`] if a port cannot be created.
    pub fn new(bus: &Bus, service: &'static str) -> Result<Self, ClientError> {
        let answers = bus.subscriber::<Ans>()?;
        let requests = bus.publisher::<Req>()?;
        // Answers to somebody else's earlier requests are not ours.
        answers.drain(|_| {})?;
        Ok(RequestClient {
            instance: bus.instance().clone(),
            service,
            requests,
            answers,
            stop_on_shutdown: true,
        })
    }

    /// Whether SIGINT/SIGTERM ends a wait with [`ClientError::Interrupted`] (the
    /// default). A tool that makes the joint safe after Ctrl-C turns it off: its last
    /// requests still wait for their answers.
    pub fn set_stop_on_shutdown(&mut self, stop: bool) {
        self.stop_on_shutdown = stop;
    }

    /// Publishes `request` (again each round until a subscriber has it) and returns the
    /// first answer `ours` accepts for which `done` holds; `progress` sees every answer
    /// of ours before that. Gives up after `timeout`.
    ///
    /// # Errors
    /// [`ClientError::NoService`] if nobody took the request, [`ClientError::Timeout`]
    /// if no final answer came, [`ClientError::Interrupted`] on SIGINT/SIGTERM, or a
    /// bus error.
    pub fn request(
        &self,
        request: Req,
        timeout: Duration,
        ours: impl Fn(&Ans) -> bool,
        done: impl Fn(&Ans) -> bool,
        mut progress: impl FnMut(&Ans),
    ) -> Result<Ans, ClientError> {
        let deadline = monotonic_ns().saturating_add(u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX));
        let mut sent = false;
        loop {
            if !sent {
                sent = self.requests.publish(request)? > 0;
            }
            let mut answer = None;
            self.answers.drain(|a| {
                if answer.is_none() && ours(&a) {
                    if done(&a) {
                        answer = Some(a);
                    } else {
                        progress(&a);
                    }
                }
            })?;
            if let Some(a) = answer {
                return Ok(a);
            }
            if monotonic_ns() >= deadline {
                return Err(if sent {
                    ClientError::Timeout {
                        service: self.service,
                        timeout,
                    }
                } else {
                    ClientError::NoService {
                        service: self.service,
                        instance: self.instance.to_string(),
                    }
                });
            }
            if !self.stop_on_shutdown {
                std::thread::sleep(POLL);
            } else if sleep_unless_stopped(POLL) == WaitOutcome::Interrupted {
                return Err(ClientError::Interrupted { service: self.service });
            }
        }
    }
}

/// Sends joint setpoints to vsj-inverter and returns its verdict.
#[derive(Debug)]
pub struct SetpointClient {
    inner: RequestClient<JointSetpoint, SetpointStatus>,
}

impl SetpointClient {
    /// The client's ports on `bus`.
    ///
    /// # Errors
    /// [`ClientError::Port`] if a port cannot be created.
    pub fn new(bus: &Bus) -> Result<Self, ClientError> {
        Ok(SetpointClient {
            inner: RequestClient::new(bus, "inverter")?,
        })
    }

    /// See [`RequestClient::set_stop_on_shutdown`].
    pub fn set_stop_on_shutdown(&mut self, stop: bool) {
        self.inner.set_stop_on_shutdown(stop);
    }

    /// Asks for joint angle `theta_j` (rad), stiffness `stiffness` (N m/rad) against an
    /// external torque `tau_e` (N m); returns the inverter's answer, accepted or not
    /// ([`SetpointStatus::is_accepted`], [`SetpointStatus::reason`]).
    ///
    /// # Errors
    /// [`ClientError`] if no answer came within `timeout`.
    pub fn send(
        &self,
        theta_j: f64,
        stiffness: f64,
        tau_e: f64,
        timeout: Duration,
    ) -> Result<SetpointStatus, ClientError> {
        // Unique per call: monotonic time, so a replayed history sample is never mistaken.
        let id = monotonic_ns().max(1);
        let sp = JointSetpoint {
            id,
            theta_j,
            stiffness,
            tau_e,
            stamp_ns: monotonic_ns(),
        };
        self.inner
            .request(sp, timeout, |s| s.setpoint_id == id, |_| true, |_| {})
    }
}

/// Asks the launcher (`vsj up`) to swap a controller make-before-break.
#[derive(Debug)]
pub struct SwapClient {
    inner: RequestClient<SwapRequest, SwapStatus>,
}

impl SwapClient {
    /// The client's ports on `bus`.
    ///
    /// # Errors
    /// [`ClientError::Port`] if a port cannot be created.
    pub fn new(bus: &Bus) -> Result<Self, ClientError> {
        Ok(SwapClient {
            inner: RequestClient::new(bus, "launcher")?,
        })
    }

    /// A fresh request id.
    #[must_use]
    pub fn fresh_id() -> u64 {
        monotonic_ns().max(1)
    }

    /// Restarts `process`'s own program (with `gains`, a gains file's absolute path, if
    /// given) and hands over to it; returns the `DONE` status. `progress` sees each stage.
    ///
    /// # Errors
    /// [`ClientError::Failed`] with the launcher's reason if the swap failed (the old
    /// controller stays active), [`ClientError::BadRequest`] if the names do not fit,
    /// or as [`RequestClient::request`].
    pub fn same_program(
        &self,
        process: &str,
        gains: Option<&str>,
        timeout: Duration,
        progress: impl FnMut(&SwapStatus),
    ) -> Result<SwapStatus, ClientError> {
        let request = SwapRequest::same_program(Self::fresh_id(), process, gains).ok_or_else(|| {
            ClientError::BadRequest("the process name or the gains path is too long for a swap request".into())
        })?;
        self.swap(request, timeout, progress)
    }

    /// Sends `request` (for example [`SwapRequest::command`]: your own program) and
    /// waits for its `DONE` (or `FAILED`) stage; `progress` sees each stage before.
    ///
    /// # Errors
    /// As [`SwapClient::same_program`].
    pub fn swap(
        &self,
        request: SwapRequest,
        timeout: Duration,
        progress: impl FnMut(&SwapStatus),
    ) -> Result<SwapStatus, ClientError> {
        let id = request.id;
        let end = self.inner.request(
            request,
            timeout,
            |s| s.request_id == id,
            |s| s.stage().is_ok_and(SwapStage::is_final),
            progress,
        )?;
        if end.stage() == Ok(SwapStage::Failed) {
            return Err(ClientError::Failed(end.message_str().to_string()));
        }
        Ok(end)
    }
}
