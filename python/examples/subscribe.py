#!/usr/bin/env python3
"""Print a vsj topic's samples as JSON lines, with iceoryx2's Python package.

    python3 python/examples/subscribe.py --instance default --topic sensors --count 10

Needs a running stack (`vsj up`) in the instance and `pip install -r
python/requirements.txt`. Each line is one sample: its fields by name, SI units (see
python/vsj_types.py and docs/data.md). Stops after --count samples, after --timeout
seconds without a sample, or on Ctrl-C.
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import iceoryx2 as iox2  # noqa: E402

import vsj_types as vsj  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instance", help="vsj instance (default: $VSJ_INSTANCE or 'default')")
    parser.add_argument("--topic", default="sensors", choices=sorted(vsj.TOPICS))
    parser.add_argument("--count", type=int, default=0, help="stop after N samples (0: never)")
    parser.add_argument("--timeout", type=float, default=5.0, help="give up after this many seconds without a sample")
    args = parser.parse_args()

    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    topic = vsj.TOPICS[args.topic]
    node = iox2.NodeBuilder.new().config(vsj.instance_config(args.instance)).create(iox2.ServiceType.Ipc)
    try:
        service = vsj.open_topic(node, args.topic)
    except iox2.PublishSubscribeOpenError as e:
        print(f"cannot open {topic.service_name} in instance {vsj.instance_name(args.instance)}: {e} "
              "(is the stack up?)", file=sys.stderr)
        return 1
    # The topic's full buffer: nothing is overwritten while this process is descheduled.
    subscriber = service.subscriber_builder().buffer_size(topic.qos.subscriber_max_buffer_size).create()

    printed = 0
    last = time.monotonic()
    while True:
        try:
            node.wait(iox2.Duration.from_millis(1))
        except iox2.NodeWaitFailure:
            return 0  # Ctrl-C or SIGTERM
        while True:
            sample = subscriber.receive()
            if sample is None:
                break
            print(json.dumps(sample.payload().contents.to_dict()), flush=True)
            printed += 1
            last = time.monotonic()
            if args.count and printed >= args.count:
                return 0
        if time.monotonic() - last > args.timeout:
            print(f"no sample on {topic.service_name} for {args.timeout} s", file=sys.stderr)
            return 1


if __name__ == "__main__":
    sys.exit(main())
