"""Reads an evoadapt MCAP recording with the reference Python reader (PyPI `mcap`) and prints what the
Rust test checks, as JSON: each topic's schema name and encoding and message count, whether log times
never go back, the metadata records, and the /events log as [log time, message] pairs."""

import json
import sys

from mcap.reader import make_reader


def main(path):
    topics = {}
    monotonic = True
    last = -1
    events = []
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            entry = topics.setdefault(
                channel.topic,
                {
                    "schema": schema.name if schema else None,
                    "schema_encoding": schema.encoding if schema else None,
                    "message_encoding": channel.message_encoding,
                    "count": 0,
                },
            )
            entry["count"] += 1
            decoded = json.loads(message.data)
            if channel.topic == "/events":
                events.append([message.log_time, decoded["message"]])
            monotonic = monotonic and message.log_time >= last
            last = message.log_time
        metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    json.dump({"topics": topics, "monotonic": monotonic, "metadata": metadata, "events": events}, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
