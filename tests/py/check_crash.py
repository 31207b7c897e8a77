#!/usr/bin/env python3
"""Reads a teleop recording as a user would, with the official `mcap` reader, after a crash.

    python check_crash.py FILE.mcap [--summary]

Opens the file with `mcap.reader.make_reader(open(FILE, 'rb'))` — the ordinary reader, which
for a file picks the seeking reader and falls back to reading from the start when the file has
no summary — and reads every message with `iter_messages()`, then decodes every ros2msg/CDR
message with `mcap_ros2.decoder.DecoderFactory` (`iter_decoded_messages`). Ticks on
/teleop/tick must be consecutive. With --summary the file must have a summary section whose
statistics count, per channel, exactly the messages read.

Prints a one-line JSON report: messages per topic, the first and last tick, and the last 300
ticks as [tick, bits of x_s.x, bits of x_s.y] (the doubles' IEEE bits, to match exactly what
a client received); exits non-zero with
the reason on the first failure.
"""

import json
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

TOPIC = "/teleop/tick"
TAIL = 300


class CheckFailed(Exception):
    pass


def fail(why):
    raise CheckFailed(why)


def bits(x):
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def check(path, want_summary):
    topics = {}
    cdr_topics = set()
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            if channel.message_encoding == "cdr":
                cdr_topics.add(channel.topic)
            elif channel.message_encoding == "json":
                json.loads(message.data)

    ticks = 0
    first = last = None
    tail = []
    decoded = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, m in reader.iter_decoded_messages(topics=sorted(cdr_topics)):
            decoded += 1
            if channel.topic != TOPIC:
                continue
            if last is not None and m.tick != last + 1:
                fail(f"tick {m.tick} follows tick {last}")
            if first is None:
                first = m.tick
            last = m.tick
            ticks += 1
            tail.append([m.tick, bits(m.x_s[0]), bits(m.x_s[1])])
            if len(tail) > TAIL:
                tail.pop(0)
    if decoded != sum(n for t, n in topics.items() if t in cdr_topics):
        fail(f"{decoded} CDR messages decoded, {sum(topics.values())} read")

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = sorted(m.name for m in reader.iter_metadata())
    report_summary = None
    if summary is not None:
        counts = summary.statistics.channel_message_counts
        by_topic = {summary.channels[c].topic: n for c, n in counts.items()}
        report_summary = {"messages": summary.statistics.message_count, "topics": by_topic,
                          "chunks": len(summary.chunk_indexes)}
        if by_topic != topics:
            fail(f"the summary counts {by_topic}, the file holds {topics}")
    elif want_summary:
        fail("no summary section")

    return {
        "messages": sum(topics.values()),
        "topics": topics,
        "ticks": ticks,
        "first_tick": first,
        "last_tick": last,
        "tail": tail,
        "summary": report_summary,
        "metadata": metadata,
    }


def main(argv):
    if len(argv) not in (2, 3) or (len(argv) == 3 and argv[2] != "--summary"):
        print(f"usage: {argv[0]} FILE.mcap [--summary]", file=sys.stderr)
        return 2
    try:
        report = check(argv[1], len(argv) == 3)
    except CheckFailed as e:
        print(f"check_crash: {argv[1]}: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # a reader error: the file does not read as it is
        print(f"check_crash: {argv[1]}: cannot read: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
