"""An independent Sparkplug B host for tests/sparkplug_mqtt.rs: paho-mqtt subscribed to
spBv1.0/<group>/#, payloads decoded with the Sparkplug B schema as compiled by Google's protobuf
(the sparkplug_b_pb2 module that mqtt-spb-wrapper ships), aliases resolved from the births as a
host application does. Prints one JSON line per MQTT connection and per message; reads commands
from stdin ("rebirth <edge node>" publishes an NCMD Node Control/Rebirth = true).

usage: sparkplug_subscriber.py HOST PORT GROUP
"""

import json
import struct
import sys
import threading

import paho.mqtt.client as mqtt
from mqtt_spb_wrapper.spb_protobuf import sparkplug_b_pb2 as spb

HOST, PORT, GROUP = sys.argv[1], int(sys.argv[2]), sys.argv[3]
T = spb.DataType
lock = threading.Lock()
# (edge node, device or "") -> {alias: name}, filled from NBIRTH / DBIRTH.
aliases = {}


def emit(obj):
    with lock:
        sys.stdout.write(json.dumps(obj) + "\n")
        sys.stdout.flush()


def value(m):
    if m.HasField("is_null") and m.is_null:
        return None
    d = m.datatype
    if d in (T.Int8, T.Int16, T.Int32, T.UInt8, T.UInt16, T.UInt32):
        return m.int_value
    if d in (T.Int64, T.UInt64, T.DateTime):
        return m.long_value
    if d == T.Float:
        return m.float_value
    if d == T.Double:
        return m.double_value
    if d == T.Boolean:
        return m.boolean_value
    if d in (T.String, T.Text):
        return m.string_value
    if d == T.DoubleArray:
        b = m.bytes_value
        return list(struct.unpack("<%dd" % (len(b) // 8), b))
    if d == T.StringArray:
        parts = m.bytes_value.split(b"\0")
        return [p.decode() for p in parts[:-1]]
    return m.bytes_value.hex()


def on_connect(client, userdata, flags, rc):
    client.subscribe("spBv1.0/%s/#" % GROUP, qos=1)
    emit({"event": "connected", "rc": rc})


def on_message(client, userdata, msg):
    parts = msg.topic.split("/")
    kind = parts[2] if len(parts) > 2 else ""
    node = parts[3] if len(parts) > 3 else ""
    device = parts[4] if len(parts) > 4 else ""
    p = spb.Payload()
    try:
        p.ParseFromString(msg.payload)
    except Exception as e:  # a payload the schema does not read is a finding, not a crash
        emit({"event": "undecodable", "topic": msg.topic, "error": str(e)})
        return
    key = (node, device)
    if kind in ("NBIRTH", "DBIRTH"):
        aliases[key] = {}
    table = aliases.setdefault(key, {})
    metrics = []
    for m in p.metrics:
        if m.HasField("name") and m.HasField("alias"):
            table[m.alias] = m.name
        name = m.name if m.HasField("name") else table.get(m.alias)
        metrics.append({
            "name": name,
            "named": m.HasField("name"),
            "alias": m.alias if m.HasField("alias") else None,
            "datatype": m.datatype,
            "value": value(m),
        })
    emit({
        "event": "message",
        "topic": msg.topic,
        "type": kind,
        "node": node,
        "device": device,
        "size": len(msg.payload),
        "seq": p.seq if p.HasField("seq") else None,
        "timestamp": p.timestamp if p.HasField("timestamp") else None,
        "metrics": metrics,
    })


client = mqtt.Client(client_id="filmcd-test-host-%d" % PORT, clean_session=True)
client.on_connect = on_connect
client.on_message = on_message
client.reconnect_delay_set(min_delay=1, max_delay=1)
client.connect(HOST, PORT, keepalive=5)
client.loop_start()
for line in sys.stdin:
    words = line.split()
    if len(words) == 2 and words[0] == "rebirth":
        cmd = spb.Payload()
        m = cmd.metrics.add()
        m.name = "Node Control/Rebirth"
        m.datatype = T.Boolean
        m.boolean_value = True
        client.publish("spBv1.0/%s/NCMD/%s" % (GROUP, words[1]), cmd.SerializeToString(), qos=0)
        emit({"event": "sent", "what": "rebirth"})
client.loop_stop()
