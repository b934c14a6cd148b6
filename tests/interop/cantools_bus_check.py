"""An independent decoder for tests/can_dbc_bus.rs: joins the filmcd plant's CAN hub through
python-can's `cannelloni` interface (PyPI can-cannelloni) and decodes every frame it sees for a
while with `cantools` (PyPI) against a DBC, checking each signal against the DBC's range.
Prints READY once joined, then one JSON object: frames, frames per message name, and the
problems found (identifiers the DBC does not know, frames it cannot decode, values outside their
signal's range).

usage: cantools_bus_check.py HOST:PORT DBC SECONDS
"""

import json
import sys
import time

import can
import cantools

addr, dbc_path, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
db = cantools.database.load_file(dbc_path)
bus = can.Bus(interface="cannelloni", channel=addr, reconnect=False)
print("READY", flush=True)
frames, by_message = 0, {}
unknown, undecodable, out_of_range = {}, [], []
end = time.monotonic() + seconds
try:
    while time.monotonic() < end:
        msg = bus.recv(timeout=0.5)
        if msg is None:
            continue
        frames += 1
        try:
            m = db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            unknown[hex(msg.arbitration_id)] = unknown.get(hex(msg.arbitration_id), 0) + 1
            continue
        by_message[m.name] = by_message.get(m.name, 0) + 1
        try:
            values = m.decode(bytes(msg.data), decode_choices=False, scaling=True)
        except Exception as e:  # a frame the DBC does not describe is a finding
            if len(undecodable) < 20:
                undecodable.append("%s %s: %s" % (m.name, bytes(msg.data).hex(), e))
            continue
        for name, v in values.items():
            s = m.get_signal_by_name(name)
            lo, hi = s.minimum, s.maximum
            if (lo is not None and v < lo - 1e-9) or (hi is not None and v > hi + 1e-9):
                if len(out_of_range) < 20:
                    out_of_range.append("%s.%s = %s outside [%s, %s]" % (m.name, name, v, lo, hi))
finally:
    bus.shutdown()
print(json.dumps({
    "frames": frames,
    "by_message": by_message,
    "unknown": unknown,
    "undecodable": undecodable,
    "out_of_range": out_of_range,
}))
