//! Request-response for the controller swap: the launcher asks vsj-io to switch the
//! active controller and vsj-io acknowledges at a cycle boundary.

use core::time::Duration;
use std::time::Instant;

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::service::builder::request_response::{
    RequestResponseCreateError, RequestResponseOpenError, RequestResponseOpenOrCreateError,
};
use iceoryx2::service::port_factory::request_response;

use crate::bus::{Bus, Svc, service_name, shutdown_requested};
use crate::error::{RpcError, src};
use crate::topic::{ACTIVATE_QOS, ACTIVATE_SERVICE_NAME, Instance};
use crate::types::{ActivateRequest, ActivateResponse};

type RrFactory = request_response::PortFactory<Svc, ActivateRequest, (), ActivateResponse, ()>;

/// How often the client looks for the response while waiting.
const POLL_INTERVAL: Duration = Duration::from_micros(200);

impl Bus {
    /// The server side of controller activation, for vsj-io.
    ///
    /// # Errors
    /// [`RpcError::Service`] or [`RpcError::Port`] if the service or the server port
    /// cannot be created (e.g. two vsj-io processes in one instance).
    pub fn activate_server(&self) -> Result<ActivateServer, RpcError> {
        let service = self.open_activate()?;
        let server = service.server_builder().create().map_err(|e| RpcError::Port {
            instance: self.instance().clone(),
            what: "server",
            source: src(e),
        })?;
        Ok(ActivateServer {
            server,
            _service: service,
            instance: self.instance().clone(),
        })
    }

    /// The client side of controller activation, for the launcher and tools.
    ///
    /// # Errors
    /// [`RpcError::Service`] or [`RpcError::Port`] if the service or the client port
    /// cannot be created.
    pub fn activate_client(&self) -> Result<ActivateClient, RpcError> {
        let service = self.open_activate()?;
        let client = service.client_builder().create().map_err(|e| RpcError::Port {
            instance: self.instance().clone(),
            what: "client",
            source: src(e),
        })?;
        Ok(ActivateClient {
            client,
            _service: service,
            instance: self.instance().clone(),
        })
    }

    fn open_activate(&self) -> Result<RrFactory, RpcError> {
        let qos = ACTIVATE_QOS;
        let name = service_name(ACTIVATE_SERVICE_NAME).map_err(|e| RpcError::Service {
            instance: self.instance().clone(),
            source: src(e),
        })?;
        let mut attempt = 0;
        loop {
            let result = self
                .node()
                .service_builder(&name)
                .request_response::<ActivateRequest, ActivateResponse>()
                .max_servers(qos.max_servers)
                .max_clients(qos.max_clients)
                .max_nodes(qos.max_nodes)
                .max_active_requests_per_client(qos.max_active_requests_per_client)
                .max_response_buffer_size(qos.max_response_buffer_size)
                .open_or_create();
            match result {
                Ok(service) => return Ok(service),
                Err(e) if attempt < 20 && rr_is_transient(e) => {
                    attempt += 1;
                    std::thread::sleep(Duration::from_millis(10));
                }
                Err(e) => {
                    return Err(RpcError::Service {
                        instance: self.instance().clone(),
                        source: src(e),
                    });
                }
            }
        }
    }
}

fn rr_is_transient(e: RequestResponseOpenOrCreateError) -> bool {
    use RequestResponseCreateError as C;
    use RequestResponseOpenError as O;
    use RequestResponseOpenOrCreateError as E;
    matches!(
        e,
        E::SystemInFlux
            | E::RequestResponseOpenError(O::IsMarkedForDestruction | O::DoesNotExist)
            | E::RequestResponseCreateError(C::AlreadyExists | C::IsBeingCreatedByAnotherInstance)
    )
}

/// vsj-io's end of the activation service. Poll it once per cycle with
/// [`ActivateServer::receive`] (never blocks).
#[derive(Debug)]
pub struct ActivateServer {
    server: Server<Svc, ActivateRequest, (), ActivateResponse, ()>,
    _service: RrFactory,
    instance: Instance,
}

impl ActivateServer {
    /// The next pending activation request, if any. Keep the returned
    /// [`IncomingActivation`] until the switch has happened (it may span cycles), then
    /// [`respond`](IncomingActivation::respond).
    ///
    /// # Errors
    /// [`RpcError::Receive`] if the connection to a client is corrupted.
    pub fn receive(&self) -> Result<Option<IncomingActivation>, RpcError> {
        match self.server.receive() {
            Ok(Some(active)) => Ok(Some(IncomingActivation {
                request: *active.payload(),
                active,
                instance: self.instance.clone(),
            })),
            Ok(None) => Ok(None),
            Err(e) => Err(RpcError::Receive {
                instance: self.instance.clone(),
                source: src(e),
            }),
        }
    }

    /// Answers every pending request at once with `decide`; returns how many were
    /// answered. For a server that can decide without waiting for a cycle boundary.
    ///
    /// # Errors
    /// As [`ActivateServer::receive`] and [`IncomingActivation::respond`].
    pub fn serve(&self, mut decide: impl FnMut(ActivateRequest) -> ActivateResponse) -> Result<usize, RpcError> {
        let mut n = 0;
        while let Some(incoming) = self.receive()? {
            let response = decide(incoming.request());
            incoming.respond(response)?;
            n += 1;
        }
        Ok(n)
    }
}

/// A received activation request awaiting its response.
#[derive(Debug)]
pub struct IncomingActivation {
    request: ActivateRequest,
    active: ActiveRequest<Svc, ActivateRequest, (), ActivateResponse, ()>,
    instance: Instance,
}

impl IncomingActivation {
    /// The request.
    #[must_use]
    pub fn request(&self) -> ActivateRequest {
        self.request
    }

    /// Whether the client still waits for the answer (false once it gave up).
    #[must_use]
    pub fn is_connected(&self) -> bool {
        self.active.is_connected()
    }

    /// Sends the response and completes the request.
    ///
    /// # Errors
    /// [`RpcError::Respond`] if the response cannot be delivered (e.g. the client has
    /// gone).
    pub fn respond(self, response: ActivateResponse) -> Result<(), RpcError> {
        self.active.send_copy(response).map_err(|e| RpcError::Respond {
            instance: self.instance.clone(),
            source: src(e),
        })
    }
}

/// The launcher's end of the activation service.
#[derive(Debug)]
pub struct ActivateClient {
    client: Client<Svc, ActivateRequest, (), ActivateResponse, ()>,
    _service: RrFactory,
    instance: Instance,
}

impl ActivateClient {
    /// Sends `request` and waits up to `timeout` for vsj-io's answer.
    ///
    /// # Errors
    /// [`RpcError::NoServer`] if no vsj-io serves the instance, [`RpcError::Timeout`]
    /// if it does not answer in time, [`RpcError::Interrupted`] on a shutdown request,
    /// [`RpcError::Send`] / [`RpcError::Receive`] on transport failures.
    pub fn activate(&self, request: ActivateRequest, timeout: Duration) -> Result<ActivateResponse, RpcError> {
        let pending = self.client.send_copy(request).map_err(|e| RpcError::Send {
            instance: self.instance.clone(),
            source: src(e),
        })?;
        if pending.number_of_server_connections() == 0 {
            return Err(RpcError::NoServer {
                instance: self.instance.clone(),
            });
        }
        let deadline = Instant::now().checked_add(timeout);
        loop {
            match pending.receive() {
                Ok(Some(response)) => return Ok(*response.payload()),
                Ok(None) => {}
                Err(e) => {
                    return Err(RpcError::Receive {
                        instance: self.instance.clone(),
                        source: src(e),
                    });
                }
            }
            if shutdown_requested() {
                return Err(RpcError::Interrupted);
            }
            if deadline.is_some_and(|d| Instant::now() >= d) {
                return Err(RpcError::Timeout {
                    instance: self.instance.clone(),
                    timeout,
                });
            }
            std::thread::sleep(POLL_INTERVAL);
        }
    }
}
