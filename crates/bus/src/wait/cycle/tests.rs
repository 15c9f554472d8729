//! [`CycleWaiter`] and [`Pacer`] on the system clock, with items sent by another thread.

use std::os::fd::AsRawFd;
use std::os::unix::net::UnixDatagram;

use super::*;
use crate::error::WaitError;
use crate::time::monotonic_ns;
use crate::wait::sys;

/// Items sent by another thread at given times over a datagram socket, as another
/// process would publish them.
struct Sent {
    rx: UnixDatagram,
    fds: [libc::pollfd; 1],
}

impl Sent {
    fn start(times: Vec<u64>) -> (Sent, std::thread::JoinHandle<()>) {
        let (tx, rx) = UnixDatagram::pair().expect("socket pair");
        rx.set_nonblocking(true).expect("non-blocking");
        let fd = rx.as_raw_fd();
        let sender = std::thread::spawn(move || {
            // Punctual, as a rig's frames are: paced by a hybrid pacer.
            let mut pacer = Pacer::new(WaitPolicy::new(WaitMode::Hybrid), Duration::from_millis(2));
            for (k, t) in times.into_iter().enumerate() {
                if !pacer.sleep_until(t).unwrap_or(false) {
                    return;
                }
                let _ = tx.send(&(k as u64).to_le_bytes());
            }
        });
        (
            Sent {
                rx,
                fds: [sys::pollfd(fd)],
            },
            sender,
        )
    }
}

impl WaitSource for Sent {
    type Item = u64;
    type Error = WaitError;
    fn take(&mut self) -> Result<Option<u64>, WaitError> {
        let mut b = [0u8; 8];
        match self.rx.recv(&mut b) {
            Ok(8) => Ok(Some(u64::from_le_bytes(b))),
            _ => Ok(None),
        }
    }
    fn fds(&mut self) -> &mut [libc::pollfd] {
        &mut self.fds
    }
    fn clear(&mut self) -> Result<(), WaitError> {
        Ok(())
    }
}

/// Never yields anything.
struct Silent {
    fds: [libc::pollfd; 0],
}

impl WaitSource for Silent {
    type Item = ();
    type Error = WaitError;
    fn take(&mut self) -> Result<Option<()>, WaitError> {
        Ok(None)
    }
    fn fds(&mut self) -> &mut [libc::pollfd] {
        &mut self.fds
    }
    fn clear(&mut self) -> Result<(), WaitError> {
        Ok(())
    }
}

#[test]
fn every_mode_delivers_a_periodic_stream_from_another_thread_in_order() {
    let period = 2_000_000; // 2 ms
    for mode in WaitMode::ALL {
        let t0 = monotonic_ns() + 2_000_000;
        let n = 200u64;
        let (mut src, sender) = Sent::start((0..n).map(|k| t0 + k * period).collect());
        let mut w = CycleWaiter::new(WaitPolicy::new(mode), Duration::from_nanos(period));
        for k in 0..n {
            match w.wait(&mut src, Duration::from_millis(500)).expect("waits") {
                Waited::Item(i, arrival) => {
                    assert_eq!(i, k, "{mode}");
                    w.arrived(arrival, 1);
                }
                other => panic!("{mode}, item {k}: {other:?}"),
            }
        }
        sender.join().expect("sender");
        let s = w.stats();
        assert_eq!(s.items, n);
        // How many are caught by polling depends on this machine's scheduler (the
        // simulated-clock tests below judge that); event mode never polls.
        if mode == WaitMode::Event {
            assert_eq!((s.caught_polling, s.spin_ns), (0, 0), "{s:?}");
        }
    }
}

#[test]
fn event_mode_never_polls_and_a_deadline_wait_times_out() {
    let mut src = Silent { fds: [] };
    for mode in WaitMode::ALL {
        let mut w = CycleWaiter::new(WaitPolicy::new(mode), Duration::from_millis(1));
        let deadline = monotonic_ns() + 300_000;
        assert_eq!(w.wait_until(&mut src, deadline).expect("waits"), Waited::Timeout);
        assert!(monotonic_ns() >= deadline);
        if mode == WaitMode::Event {
            assert_eq!(w.stats().spin_ns, 0);
        } else {
            assert!(w.stats().spin_ns > 0);
        }
    }
}

#[test]
fn the_pacer_reaches_its_times_without_returning_early() {
    for mode in WaitMode::ALL {
        let mut p = Pacer::new(WaitPolicy::new(mode), Duration::from_millis(1));
        let t0 = monotonic_ns();
        for k in 1..=20u64 {
            let at = t0 + k * 1_000_000;
            assert!(p.sleep_until(at).expect("sleeps"));
            assert!(monotonic_ns() >= at, "{mode}: returned before its time");
        }
        assert_eq!(p.stats().items, 20);
    }
}

#[test]
fn bounds_leave_room_in_the_period() {
    let (lead, jitter) = bounds(1_000_000, Duration::from_millis(2));
    assert_eq!((lead, jitter), (450_000, 250_000));
    let (lead, jitter) = bounds(100_000, Duration::from_millis(2));
    assert_eq!((lead, jitter), (45_000, 25_000));
    let (lead, _) = bounds(1_000_000, Duration::from_micros(100));
    assert_eq!(lead, 100_000);
}
