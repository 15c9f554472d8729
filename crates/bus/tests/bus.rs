//! End-to-end tests of vsj-bus over real iceoryx2 shared memory. Every test uses its
//! own instance and removes its files at the end; nothing is timed.

// Test code: helpers outside `#[test]` fns panic on failure just like the tests do
// (clippy.toml allows unwrap in tests, but not in their helper functions).
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use vsj_bus::HealthState;

use vsj_bus::*;

/// Removes the instance's files when dropped (also when the test panics). Declare it
/// before the buses of the test so that it drops after them.
struct Cleanup(Instance);

impl Cleanup {
    fn new(tag: &str) -> Self {
        Self(Instance::unique(tag))
    }

    /// Asserting teardown, for the normal end of a test.
    fn finish(self) {
        let instance = self.0.clone();
        std::mem::forget(self);
        remove_instance_files(&instance).expect("remove instance files");
        assert!(
            !std::path::Path::new(&instance.root_path()).exists(),
            "root dir left behind"
        );
        assert_eq!(shm_objects(&instance), 0, "shm objects left behind");
    }
}

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = remove_instance_files(&self.0);
    }
}

fn shm_objects(instance: &Instance) -> usize {
    let prefix = instance.prefix();
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .count()
        })
        .unwrap_or(0)
}

fn sensor(seq: u64) -> SensorSample {
    SensorSample {
        seq,
        rig_time_us: seq * 1000,
        host_rx_ns: monotonic_ns(),
        theta_a: 1.0 + seq as f64,
        theta_b: -2.0,
        omega_a: 0.5,
        omega_b: -0.5,
        force_a: 10.0,
        force_b: 11.0,
        theta_j: 0.25,
        omega_j: 0.01,
        torque_a: 0.2,
        torque_b: -0.1,
        controller_id: 0,
        rig_flags: 0x5,
        io_flags: SensorSample::MOTORS_ENABLED,
    }
}

/// Waits for a notification, allowing for spurious wake-ups; generous deadline.
fn wait_for<T: Message>(waiter: &Waiter, sub: &Subscriber<T>) -> Option<T> {
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        match waiter.wait(Duration::from_millis(500)).unwrap() {
            WaitOutcome::Interrupted => panic!("interrupted"),
            WaitOutcome::Timeout | WaitOutcome::Notified => {
                if let Some(v) = sub.receive().unwrap() {
                    return Some(v);
                }
            }
        }
    }
    None
}

#[test]
fn sensor_sample_round_trip_between_two_nodes() {
    let cleanup = Cleanup::new("roundtrip");
    {
        let io = Bus::open(&cleanup.0, "vsj-io").unwrap();
        let ctl = Bus::open(&cleanup.0, "vsj-pid").unwrap();
        let sub = ctl.subscriber::<SensorSample>().unwrap();
        let waiter = sub.waiter().unwrap();
        let publisher = io.publisher::<SensorSample>().unwrap();

        let sent = sensor(7);
        assert_eq!(publisher.publish_and_notify(sent).unwrap(), 1);
        let got = wait_for(&waiter, &sub).expect("sample arrives");
        assert_eq!(got, sent);
        assert_eq!(sub.receive().unwrap(), None);

        // And back: a command answering it, received with latest().
        let torque_sub = io.subscriber::<TorqueCommand>().unwrap();
        let torque_pub = ctl.publisher::<TorqueCommand>().unwrap();
        let cmd = TorqueCommand {
            seq: got.seq,
            controller_id: 1,
            torque_a: 0.1,
            torque_b: -0.1,
            sent_ns: monotonic_ns(),
        };
        torque_pub.publish(cmd).unwrap();
        torque_pub.publish(TorqueCommand { seq: 8, ..cmd }).unwrap();
        assert_eq!(torque_sub.latest().unwrap(), Some(TorqueCommand { seq: 8, ..cmd }));
        assert_eq!(torque_sub.latest().unwrap(), None);
    }
    cleanup.finish();
}

#[test]
fn burst_of_1000_arrives_complete_and_in_order() {
    let cleanup = Cleanup::new("burst");
    {
        let a = Bus::open(&cleanup.0, "burst-pub").unwrap();
        let b = Bus::open(&cleanup.0, "burst-sub").unwrap();
        let sub = b.subscriber::<SensorSample>().unwrap();
        assert!(sub.buffer_size() >= 1000);
        let publisher = a.publisher::<SensorSample>().unwrap();
        for seq in 0..1000 {
            publisher.publish_and_notify(sensor(seq)).unwrap();
        }
        let mut seqs = Vec::new();
        let n = sub.drain(|s| seqs.push(s.seq)).unwrap();
        assert_eq!(n, 1000);
        assert_eq!(seqs, (0..1000).collect::<Vec<_>>());
    }
    cleanup.finish();
}

#[test]
fn torque_takes_a_third_publisher_for_the_swap() {
    let cleanup = Cleanup::new("swap-pubs");
    {
        let buses: Vec<Bus> = (0..3)
            .map(|i| Bus::open(&cleanup.0, &format!("ctl-{i}")).unwrap())
            .collect();
        let sub = buses[0].subscriber::<TorqueCommand>().unwrap();
        let pubs: Vec<_> = buses.iter().map(|b| b.publisher::<TorqueCommand>().unwrap()).collect();
        for (i, p) in pubs.iter().enumerate() {
            let id = i as u64 + 1;
            p.publish(TorqueCommand {
                controller_id: id,
                ..Default::default()
            })
            .unwrap();
        }
        let mut ids = Vec::new();
        sub.drain(|c| ids.push(c.controller_id)).unwrap();
        ids.sort_unstable();
        assert_eq!(ids, vec![1, 2, 3]);

        // The limit is explicit and reported as such.
        let max = Topic::Torque.qos().max_publishers;
        let more: Vec<_> = (3..max)
            .map(|_| buses[0].publisher::<TorqueCommand>().unwrap())
            .collect();
        assert_eq!(pubs.len() + more.len(), max);
        let err = buses[0].publisher::<TorqueCommand>().unwrap_err();
        assert!(
            matches!(
                err,
                PortError::TooManyPorts {
                    topic: Topic::Torque,
                    kind: PortKind::Publisher,
                    ..
                }
            ),
            "{err:?}"
        );
    }
    cleanup.finish();
}

#[test]
fn instances_do_not_see_each_other() {
    let one = Cleanup::new("iso-a");
    let two = Cleanup::new("iso-b");
    {
        let bus_a = Bus::open(&one.0, "a").unwrap();
        let bus_b = Bus::open(&two.0, "b").unwrap();
        let sub_a = bus_a.subscriber::<SensorSample>().unwrap();
        let sub_b = bus_b.subscriber::<SensorSample>().unwrap();
        let pub_a = bus_a.publisher::<SensorSample>().unwrap();

        assert_eq!(pub_a.publish_and_notify(sensor(1)).unwrap(), 1);
        assert_eq!(sub_a.receive().unwrap().map(|s| s.seq), Some(1));
        assert_eq!(sub_b.receive().unwrap(), None);

        let names_a: Vec<_> = list_nodes(&one.0).unwrap().into_iter().map(|n| n.name).collect();
        let names_b: Vec<_> = list_nodes(&two.0).unwrap().into_iter().map(|n| n.name).collect();
        assert_eq!(names_a, vec!["a".to_owned()]);
        assert_eq!(names_b, vec!["b".to_owned()]);
    }
    one.finish();
    two.finish();
}

#[test]
fn late_subscriber_gets_last_state_from_history() {
    let cleanup = Cleanup::new("history");
    {
        let inverter = Bus::open(&cleanup.0, "vsj-inverter").unwrap();
        let dash = Bus::open(&cleanup.0, "vsj-dash").unwrap();
        let publisher = inverter.publisher::<SetpointStatus>().unwrap();
        for id in 1..=3 {
            publisher
                .publish(SetpointStatus {
                    setpoint_id: id,
                    accepted: 1,
                    ..Default::default()
                })
                .unwrap();
        }
        let sub = dash.subscriber::<SetpointStatus>().unwrap();
        assert_eq!(sub.receive().unwrap(), None, "history comes with the publisher");
        publisher.update_connections().unwrap();
        let got = sub.latest().unwrap().expect("history sample");
        assert_eq!(got.setpoint_id, 3);
        assert!(got.is_accepted());
    }
    cleanup.finish();
}

#[test]
fn activation_request_response_round_trip() {
    let cleanup = Cleanup::new("activate");
    {
        let launcher = Bus::open(&cleanup.0, "vsj").unwrap();
        let client = launcher.activate_client().unwrap();

        // No vsj-io yet.
        let err = client
            .activate(ActivateRequest::default(), Duration::from_secs(1))
            .unwrap_err();
        assert!(matches!(err, RpcError::NoServer { .. }), "{err:?}");

        let (ready_tx, ready_rx) = mpsc::channel();
        let instance = cleanup.0.clone();
        let server_thread = std::thread::spawn(move || {
            // vsj-io's side: polled once per "cycle", never blocking.
            let io = Bus::open(&instance, "vsj-io").unwrap();
            let server = io.activate_server().unwrap();
            ready_tx.send(()).unwrap();
            let deadline = Instant::now() + Duration::from_secs(20);
            let mut cycle = 100;
            while Instant::now() < deadline {
                cycle += 1;
                if let Some(incoming) = server.receive().unwrap() {
                    let req = incoming.request();
                    incoming
                        .respond(ActivateResponse {
                            active_controller_id: req.controller_id,
                            switched_at_seq: req.from_seq.max(cycle + 1),
                            reason: ActivateResponse::OK,
                            accepted: 1,
                            ..Default::default()
                        })
                        .unwrap();
                    return req;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            panic!("no request");
        });
        ready_rx.recv_timeout(Duration::from_secs(20)).unwrap();

        let request = ActivateRequest {
            controller_id: 2,
            from_seq: 5000,
        };
        let response = client.activate(request, Duration::from_secs(20)).unwrap();
        assert!(response.is_accepted());
        assert_eq!(response.active_controller_id, 2);
        assert_eq!(response.switched_at_seq, 5000);
        assert_eq!(server_thread.join().unwrap(), request);
    }
    cleanup.finish();
}

#[test]
fn any_subscriber_echoes_by_topic_name() {
    let cleanup = Cleanup::new("echo");
    {
        let bus = Bus::open(&cleanup.0, "vsj-echo").unwrap();
        let topic: Topic = "health".parse().unwrap();
        let sub = bus.subscribe_any(topic).unwrap();
        let waiter = sub.waiter().unwrap();
        let publisher = bus.publisher::<Health>().unwrap();
        publisher
            .publish_and_notify(Health::new("vsj-io", HealthState::Running))
            .unwrap();
        assert_ne!(waiter.wait(Duration::from_secs(10)).unwrap(), WaitOutcome::Interrupted);
        let mut got = Vec::new();
        sub.drain(|s| got.push(s)).unwrap();
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].topic(), Topic::Health);
        let AnySample::Health(h) = got[0] else {
            panic!("{:?}", got[0])
        };
        assert_eq!(h.name_str(), "vsj-io");
        assert_eq!(HealthState::name_of(h.state), "running");
    }
    cleanup.finish();
}

#[test]
fn waiter_times_out_without_publisher() {
    let cleanup = Cleanup::new("timeout");
    {
        let bus = Bus::open(&cleanup.0, "lonely").unwrap();
        let sub = bus.subscriber::<IoStatus>().unwrap();
        let waiter = sub.waiter().unwrap();
        assert_eq!(waiter.wait(Duration::from_millis(20)).unwrap(), WaitOutcome::Timeout);
        let empty = Waiter::new().unwrap();
        assert!(matches!(empty.wait(Duration::from_millis(1)), Err(WaitError::Empty)));
    }
    cleanup.finish();
}

#[test]
fn remove_instance_files_refuses_while_alive() {
    let cleanup = Cleanup::new("inuse");
    {
        let bus = Bus::open(&cleanup.0, "alive").unwrap();
        let _p = bus.publisher::<Health>().unwrap();
        let err = remove_instance_files(&cleanup.0).unwrap_err();
        assert!(matches!(err, AdminError::InUse { alive: 1, .. }), "{err:?}");
        assert!(shm_objects(&cleanup.0) > 0);
    }
    cleanup.finish();
}

// ---- tests with a child process -------------------------------------------------

const HELPER_ENV: &str = "VSJ_BUS_TEST_HELPER";
const HELPER_INSTANCE_ENV: &str = "VSJ_BUS_TEST_INSTANCE";

/// Not a test: the body of the child processes below. Does nothing unless the
/// helper environment variable is set.
#[test]
fn helper_child() {
    let Ok(mode) = std::env::var(HELPER_ENV) else {
        return;
    };
    let instance = Instance::new(&std::env::var(HELPER_INSTANCE_ENV).unwrap()).unwrap();
    match mode.as_str() {
        // Opens a node with a publisher and idles until killed.
        "victim" => {
            let bus = Bus::open(&instance, "victim").unwrap();
            let _torque = bus.publisher::<TorqueCommand>().unwrap();
            println!("READY");
            let deadline = Instant::now() + Duration::from_secs(60);
            while Instant::now() < deadline {
                if bus.sleep(Duration::from_millis(100)) == WaitOutcome::Interrupted {
                    break;
                }
            }
        }
        // Waits for sensor samples until SIGTERM ends the wait.
        "waiter" => {
            let bus = Bus::open(&instance, "waiter").unwrap();
            let sensors = bus.subscriber::<SensorSample>().unwrap();
            let waiter = sensors.waiter().unwrap();
            println!("READY");
            let deadline = Instant::now() + Duration::from_secs(60);
            while Instant::now() < deadline {
                if waiter.wait(Duration::from_millis(200)).unwrap() == WaitOutcome::Interrupted {
                    println!("INTERRUPTED");
                    return;
                }
            }
            panic!("never interrupted");
        }
        other => panic!("unknown helper mode {other}"),
    }
}

/// Starts this test binary as a helper child and waits until it printed READY.
/// Returns the child and a receiver of its further stdout lines.
fn spawn_helper(mode: &str, instance: &Instance) -> (Child, mpsc::Receiver<String>) {
    let exe = std::env::current_exe().unwrap();
    let mut child = Command::new(exe)
        .args(["helper_child", "--exact", "--nocapture", "--test-threads=1"])
        .env(HELPER_ENV, mode)
        .env(HELPER_INSTANCE_ENV, instance.as_str())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    loop {
        match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(line) if line.ends_with("READY") => break,
            Ok(_) => {}
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("helper {mode} did not get ready: {e}");
            }
        }
    }
    (child, rx)
}

fn wait_exit(child: &mut Child) -> std::process::ExitStatus {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("child {} did not exit", child.id());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn killed_node_is_listed_dead_and_cleaned_up() {
    let cleanup = Cleanup::new("kill9");
    let (mut child, _lines) = spawn_helper("victim", &cleanup.0);
    let pid = child.id();

    let nodes = list_nodes(&cleanup.0).unwrap();
    let victim = nodes
        .iter()
        .find(|n| n.name == "victim")
        .unwrap_or_else(|| panic!("victim not listed: {nodes:?}"));
    assert_eq!(victim.state, NodeLiveness::Alive);
    assert_eq!(victim.pid, Some(pid));

    // SIGKILL to exactly this pid: no chance to clean up.
    child.kill().unwrap();
    child.wait().unwrap();

    let nodes = list_nodes(&cleanup.0).unwrap();
    let victim = nodes
        .iter()
        .find(|n| n.pid == Some(pid))
        .unwrap_or_else(|| panic!("dead victim not listed: {nodes:?}"));
    assert_eq!(victim.state, NodeLiveness::Dead);
    assert_eq!(victim.name, "victim");

    assert_eq!(cleanup_dead_nodes(&cleanup.0).unwrap(), 1);
    let nodes = list_nodes(&cleanup.0).unwrap();
    assert!(nodes.iter().all(|n| n.pid != Some(pid)), "{nodes:?}");
    assert_eq!(cleanup_dead_nodes(&cleanup.0).unwrap(), 0);

    // Its publisher slot is free again: all Torque publishers can be created.
    {
        let bus = Bus::open(&cleanup.0, "after").unwrap();
        let pubs: Vec<_> = (0..Topic::Torque.qos().max_publishers)
            .map(|_| bus.publisher::<TorqueCommand>().unwrap())
            .collect();
        assert_eq!(pubs.len(), Topic::Torque.qos().max_publishers);
    }
    cleanup.finish();
}

#[test]
fn sigterm_ends_a_wait_cleanly() {
    let cleanup = Cleanup::new("sigterm");
    let (mut child, lines) = spawn_helper("waiter", &cleanup.0);
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let status = wait_exit(&mut child);
    assert!(status.success(), "child exit: {status:?}");
    let mut rest = Vec::new();
    while let Ok(line) = lines.recv_timeout(Duration::from_secs(10)) {
        rest.push(line);
    }
    assert!(rest.iter().any(|l| l.contains("INTERRUPTED")), "{rest:?}");
    // A clean exit leaves no dead node behind.
    assert!(list_nodes(&cleanup.0).unwrap().is_empty());
    cleanup.finish();
}

#[test]
fn bus_is_send_and_limits_are_reported() {
    fn assert_send<T: Send>() {}
    assert_send::<Bus>();

    let cleanup = Cleanup::new("limits");
    {
        let bus = Bus::open(&cleanup.0, "limits").unwrap();
        let err = bus
            .subscriber_with_buffer::<SensorSample>(STREAM_BUFFER + 1)
            .unwrap_err();
        assert!(
            matches!(
                err,
                PortError::BufferTooLarge {
                    topic: Topic::Sensors,
                    ..
                }
            ),
            "{err:?}"
        );
        let small = bus.subscriber_with_buffer::<SensorSample>(4).unwrap();
        assert_eq!(small.buffer_size(), 4);
        // A small buffer keeps the newest samples (safe overflow), never blocks the
        // publisher.
        let publisher = bus.publisher::<SensorSample>().unwrap();
        for seq in 0..10 {
            publisher.publish(sensor(seq)).unwrap();
        }
        let mut seqs = Vec::new();
        small.drain(|s| seqs.push(s.seq)).unwrap();
        assert_eq!(seqs, vec![6, 7, 8, 9]);

        assert_eq!(bus.sleep(Duration::from_millis(1)), WaitOutcome::Timeout);
        assert!(!bus.shutdown_requested());
        // iceoryx2 node names are free text, but bounded in length.
        assert!(matches!(
            Bus::open(&cleanup.0, &"n".repeat(4096)),
            Err(OpenError::InvalidNodeName { .. })
        ));
    }
    cleanup.finish();
}

#[test]
fn an_unused_instance_lists_nothing_and_cleans_up_fine() {
    let instance = Instance::unique("never-opened");
    assert!(list_nodes(&instance).unwrap().is_empty());
    assert_eq!(cleanup_dead_nodes(&instance).unwrap(), 0);
    assert_eq!(remove_instance_files(&instance).unwrap(), 0);
    assert!(!std::path::Path::new(&instance.root_path()).exists());
}
