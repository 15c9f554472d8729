#!/usr/bin/env python3
"""What a client must NOT do: create a vsj topic itself, with iceoryx2's default QoS.

    python3 python/examples/wrong_qos.py --instance demo --topic sensors

Opens the topic with ``open_or_create()`` and iceoryx2's defaults (2 publishers, a
subscriber buffer of 2, ...) before the stack is up, creating it with QoS vsj cannot
use, and holds it until Ctrl-C or SIGTERM. A ``vsj up`` in the instance then refuses to
start and says which topic, which QoS values differ and which node holds it. The
end-to-end test tests/python_subscriber.rs uses it; clients use ``open()``
(vsj_types.open_topic) instead. Prints "created" once the service exists.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import iceoryx2 as iox2  # noqa: E402

import vsj_types as vsj  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instance")
    parser.add_argument("--topic", default="sensors", choices=sorted(vsj.TOPICS))
    args = parser.parse_args()

    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    topic = vsj.TOPICS[args.topic]
    node = (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new("wrong-qos-client"))
        .config(vsj.instance_config(args.instance))
        .create(iox2.ServiceType.Ipc)
    )
    service = (
        node.service_builder(iox2.ServiceName.new(topic.service_name))
        .publish_subscribe(topic.payload)
        .open_or_create()
    )
    subscriber = service.subscriber_builder().create()
    print("created", flush=True)
    while True:
        try:
            node.wait(iox2.Duration.from_millis(100))
        except iox2.NodeWaitFailure:
            break
        while subscriber.receive() is not None:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
