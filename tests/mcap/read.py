"""Read a sea MCAP export with the independent `mcap` + `mcap-ros2-support`
packages (their own ros2msg parser and CDR decoder) and print, as JSON, the
message count per topic, the metadata and a few decoded values per cycle
(floats as their IEEE 754 bits)."""
import json
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

def bits(x):
    """The IEEE 754 bits of a float, so that JSON carries it exactly."""
    return struct.unpack("<Q", struct.pack("<d", x))[0]


counts, states, commands, texts, log_time_is_t_ns = {}, {}, {}, [], True
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    for schema, channel, message, decoded in reader.iter_decoded_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        log_time_is_t_ns &= message.log_time == decoded.t_ns
        if channel.topic == "/sea/state" and decoded.seq < 200:
            states[decoded.seq] = {"q1_true": bits(decoded.truth[0]), "u_applied": bits(decoded.u_applied_nm)}
        if channel.topic == "/sea/command" and decoded.seq < 200:
            commands[decoded.seq] = {"f_des": bits(decoded.f_des[0]), "schema": schema.name}
        if channel.topic == "/sea/safety" and len(texts) < 1:
            texts.append(decoded.text)
print(json.dumps({"counts": counts, "meta": meta, "states": states, "commands": commands,
                  "texts": texts, "log_time_is_t_ns": log_time_is_t_ns}))
