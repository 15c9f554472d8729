//! iceoryx2's own CLI on a live stack, run as docs/data.md says: in the instance's
//! run-time directory, where `vsj up` wrote `config/iceoryx2.toml`.
//!
//! Skipped (with a message) when `iox2` is not on PATH: it takes minutes to build
//! (`cargo install iceoryx2-cli --version 0.10.0 --locked`), so CI does not install it.

mod common;

use std::io::Write;
use std::process::Command;
use std::time::Duration;

use common::{Stack, config, wait_data_flowing};
use vsj_bus::Topic;

fn iox2_on_path() -> bool {
    std::env::var_os("PATH").is_some_and(|path| std::env::split_paths(&path).any(|dir| dir.join("iox2").is_file()))
}

/// Runs `cd <runtime dir> && iox2 <args>` through the shell, word for word as the docs.
fn iox2(stack: &Stack, args: &str) -> String {
    let dir = stack.instance.runtime_dir();
    let line = format!("cd {} && iox2 {args}", dir.display());
    let out = Command::new("sh").arg("-c").arg(&line).output().expect("run sh");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "`{line}` failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    println!("$ {line}\n{stdout}");
    stdout
}

#[test]
fn iox2_lists_the_services_and_nodes_of_a_running_instance() {
    if !iox2_on_path() {
        // To the terminal's stderr, past the test harness's capture, so that the skip shows
        // without --nocapture.
        let mut stderr: Box<dyn Write> = match std::fs::OpenOptions::new().append(true).open("/dev/stderr") {
            Ok(file) => Box::new(file),
            Err(_) => Box::new(std::io::stderr()),
        };
        let _ = writeln!(
            stderr,
            "\nSKIPPED iox2_lists_the_services_and_nodes_of_a_running_instance: iox2 is not on PATH \
             (cargo install iceoryx2-cli --version 0.10.0 --locked)"
        );
        return;
    }
    let mut stack = Stack::start("iox2-cli", &config("launch.toml"));
    wait_data_flowing(&mut stack, 0, Duration::from_secs(60));

    let path = vsj_bus::iceoryx2_config_path(&stack.instance);
    assert_eq!(path, stack.instance.runtime_dir().join("config/iceoryx2.toml"));
    assert!(
        stack.output().contains(&path.display().to_string()),
        "vsj up does not say where the config is:\n{}",
        stack.output()
    );

    let services = iox2(&stack, "service list");
    for topic in Topic::ALL {
        let entry = format!("PublishSubscribe(\"{}\")", topic.service_name());
        assert!(services.contains(&entry), "{entry} missing from iox2 service list");
    }
    assert!(
        services.contains("Event(\"vsj/sensors\")"),
        "event service of sensors missing"
    );

    let nodes = iox2(&stack, "node list");
    for name in ["vsj-up", "vsj-io", "vsj-rig-sim", "vsj-inverter", "vsj-estimator"] {
        assert!(
            nodes.contains(&format!("name: Some(\"{name}\")")),
            "node {name} missing from iox2 node list"
        );
    }
    assert!(nodes.contains("state: Alive"), "no live node in iox2 node list");

    let details = iox2(&stack, "service details vsj/sensors");
    assert!(
        details.contains("vsj::SensorSampleV2"),
        "iox2 service details shows no payload type"
    );
}
