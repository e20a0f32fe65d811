"""Reads a pneumarm MCAP recording with the mcap library's stream reader, independently of the
server's code, and prints one JSON line the Rust test asserts on: messages per channel, the range
of their log times (ns), the cycle
numbers' range and gaps, the events' seq gaps, messages that fail their channel's JSON Schema,
the commands recorded, and whether the file ends early (cut by a kill) or has its summary.

usage: check_recording.py FILE.mcap
"""

import json
import sys

import jsonschema
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader


def main(path):
    schemas, channels, validators = {}, {}, {}
    counts, cycles, seqs, commands, schema_errors = {}, [], [], [], []
    metadata, footer, truncated, error = {}, False, False, None
    log_times = []
    with open(path, "rb") as f:
        records = StreamReader(f).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as e:  # a file cut short ends in a partial record
                truncated, error = True, f"{type(e).__name__}: {e}"
                break
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                schema = json.loads(schemas[record.schema_id].data)
                cls = jsonschema.validators.validator_for(schema)
                validators[record.id] = cls(schema)
            elif isinstance(record, Message):
                topic = channels[record.channel_id].topic
                counts[topic] = counts.get(topic, 0) + 1
                log_times.append(record.log_time)
                data = json.loads(record.data)
                for err in validators[record.channel_id].iter_errors(data):
                    schema_errors.append(f"{topic}: {err.message}")
                    break
                if topic == "/pneumarm/state":
                    cycles.append(data["cycle"])
                elif topic == "/pneumarm/events":
                    seqs.append(data["seq"])
                elif topic == "/pneumarm/commands":
                    commands.append(data)
            elif isinstance(record, Metadata):
                metadata = dict(record.metadata)
            elif isinstance(record, Footer):
                footer = True
    gaps = lambda xs: sum(1 for a, b in zip(xs, xs[1:]) if b != a + 1)
    print(
        json.dumps(
            {
                "counts": counts,
                "log_time_ns": [min(log_times), max(log_times)] if log_times else None,
                "first_cycle": cycles[0] if cycles else None,
                "last_cycle": cycles[-1] if cycles else None,
                "cycle_gaps": gaps(cycles),
                "event_seqs": seqs,
                "event_gaps": gaps(seqs),
                "schema_errors": schema_errors[:10],
                "schema_error_count": len(schema_errors),
                "commands": commands,
                "metadata": metadata,
                "footer": footer,
                "truncated": truncated,
                "error": error,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
