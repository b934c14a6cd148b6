"""An independent OPC UA client for tests/opcua_server.rs: Python asyncua (PyPI), a SCADA's view
of filmcd's server. One step per run (argv[1]); each prints JSON lines on stdout, the last one
{"done": ...}. The client's certificate and key are made in --dir on the first run.

  probe      connect once as the operator: a server that does not yet trust the client refuses
  anonymous  connect without a user: refused unless the server allows anonymous reads
  wrongpass  connect as the operator with a wrong password: refused
  viewer     log in as a viewer, read, and try to write a zone's mode: refused
  crowd      (a server with anonymous reads) open sessions without a user until one is refused;
             read and try to write as one; then a viewer is refused the slot kept for operators,
             the operator gets it; once it and one anonymous session have closed, a viewer gets in
  main       log in as the operator: browse the line, read the lane profile, subscribe to the
             raw 2 sigma until it changes, write a zone's mode and manual setpoint, then wait for
             an alarm event (the test stops the plant when it sees {"waiting": "events"})
"""

import argparse
import asyncio
import json
import socket
import sys
from pathlib import Path

from asyncua import Client, ua
from asyncua.crypto.cert_gen import setup_self_signed_certificate
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256
from cryptography.x509.oid import ExtendedKeyUsageOID

APP_URI = "urn:filmcd-test:asyncua"
NS = "urn:filmcd"


def out(**kw):
    print(json.dumps(kw), flush=True)


async def client(args, user=None, password=None):
    d = Path(args.dir)
    key, cert = d / "client-key.pem", d / "client-cert.der"
    await setup_self_signed_certificate(
        key, cert, APP_URI, socket.gethostname(),
        [ExtendedKeyUsageOID.CLIENT_AUTH], {"commonName": "filmcd-test"},
    )
    c = Client(args.url, timeout=10)
    c.application_uri = APP_URI
    await c.set_security(
        SecurityPolicyBasic256Sha256, str(cert), str(key),
        mode=ua.MessageSecurityMode.SignAndEncrypt,
    )
    if user:
        c.set_user(user)
        c.set_password(password)
    return c


async def line_node(c, line):
    ns = await c.get_namespace_index(NS)
    return ns, await c.nodes.objects.get_child([f"{ns}:Line", f"{ns}:{line}"])


async def try_connect(args, user=None, password=None):
    try:
        c = await client(args, user, password)
        await c.connect()
    except Exception as e:  # noqa: BLE001 - the refusal is the result
        return None, f"{type(e).__name__}: {e}"
    return c, None


async def step_probe(args):
    c, err = await try_connect(args, args.user, args.password)
    if c:
        await c.disconnect()
    out(done="probe", connected=c is not None, error=err)


async def step_wrongpass(args):
    c, err = await try_connect(args, args.user, args.password + "-wrong")
    if c:
        await c.disconnect()
    out(done="wrongpass", connected=c is not None, error=err)


async def step_anonymous(args):
    c, err = await try_connect(args)
    if c:
        await c.disconnect()
    out(done="anonymous", connected=c is not None, error=err)


async def write_refusal(node, value):
    try:
        await node.write_value(value)
    except ua.UaStatusCodeError as e:
        return ua.status_codes.get_name_and_doc(e.code)[0]
    return "Good"


async def step_viewer(args):
    c, err = await try_connect(args, args.viewer, args.viewer_password)
    if not c:
        out(done="viewer", connected=False, error=err)
        return
    try:
        ns, line = await line_node(c, args.line)
        zone = await line.get_child([f"{ns}:Zones", f"{ns}:{args.zone_name}"])
        mode = await zone.get_child(f"{ns}:Mode")
        before = await mode.read_value()
        refused = await write_refusal(mode, ua.Variant("manual", ua.VariantType.String))
        out(done="viewer", connected=True, mode=before, write=refused)
    finally:
        await c.disconnect()


def status_name(err):
    for name in ("BadTooManySessions", "BadUserAccessDenied", "BadIdentityTokenRejected"):
        if err and name in err:
            return name
    return err


async def step_crowd(args):
    held, refused = [], None
    try:
        for _ in range(args.crowd):
            c, err = await try_connect(args)
            if not c:
                refused = status_name(err)
                break
            held.append(c)
        result = {"anonymous": len(held), "anonymous_refused": refused}
        if held:
            ns, line = await line_node(held[0], args.line)
            profile = await line.get_child([f"{ns}:Profile", f"{ns}:LaneProfile"])
            result["anonymous_read"] = len(await profile.read_value())
            zone = await line.get_child([f"{ns}:Zones", f"{ns}:{args.zone_name}"])
            mode = await zone.get_child(f"{ns}:Mode")
            result["anonymous_write"] = await write_refusal(
                mode, ua.Variant("manual", ua.VariantType.String))
        v, err = await try_connect(args, args.viewer, args.viewer_password)
        if v:
            held.append(v)
        result["viewer_while_full"] = "Good" if v else status_name(err)
        o, err = await try_connect(args, args.user, args.password)
        if o:
            ns, line = await line_node(o, args.line)
            sigma = await line.get_child([f"{ns}:Statistics", f"{ns}:TwoSigmaRaw"])
            result["operator_read"] = await sigma.read_value()
            await o.disconnect()
        result["operator_while_full"] = "Good" if o else status_name(err)
        # The operator has gone; one session without a user closes: a viewer's share has room.
        if held:
            await held.pop(0).disconnect()
        v, err = await try_connect(args, args.viewer, args.viewer_password)
        if v:
            held.append(v)
        result["viewer_after_close"] = "Good" if v else status_name(err)
        out(done="crowd", **result)
    finally:
        for c in held:
            await c.disconnect()


class Handler:
    def __init__(self):
        self.values = []
        self.events = []

    def datachange_notification(self, node, val, data):
        self.values.append(val)

    def event_notification(self, event):
        self.events.append(event)


async def wait_until(cond, seconds):
    for _ in range(int(seconds * 10)):
        if cond():
            return True
        await asyncio.sleep(0.1)
    return cond()


async def step_main(args):
    c, err = await try_connect(args, args.user, args.password)
    if not c:
        out(done="main", connected=False, error=err)
        return
    try:
        ns, line = await line_node(c, args.line)
        children = sorted([(await n.read_browse_name()).Name for n in await line.get_children()])
        zones = await line.get_child(f"{ns}:Zones")
        zone_names = [(await n.read_browse_name()).Name for n in await zones.get_children()]
        out(browse=children, zones=len(zone_names), first_zone=min(zone_names))

        profile = await line.get_child([f"{ns}:Profile", f"{ns}:LaneProfile"])
        lanes = await profile.read_value()
        out(lane_profile=len(lanes), finite=all(x == x for x in lanes),
            value_rank=await profile.read_value_rank())

        h = Handler()
        sub = await c.create_subscription(100, h)
        two_sigma = await line.get_child([f"{ns}:Statistics", f"{ns}:TwoSigmaRaw"])
        await sub.subscribe_data_change(two_sigma)
        # The Server object, BaseEventType, with a queue: alarms come in bursts, and an event
        # item of queue size 0 or 1 keeps only the newest between two publish responses.
        await sub.subscribe_events(queuesize=200)
        changed = await wait_until(lambda: len(set(h.values)) >= 2, 60)
        out(two_sigma=h.values[:5], changed=changed)

        zone = await zones.get_child(f"{ns}:{args.zone_name}")
        mode = await zone.get_child(f"{ns}:Mode")
        manual = await zone.get_child(f"{ns}:ManualSetpoint")
        w_mode = await write_refusal(mode, ua.Variant("manual", ua.VariantType.String))
        w_sp = await write_refusal(manual, ua.Variant(args.setpoint, ua.VariantType.Double))
        w_bad = await write_refusal(manual, ua.Variant(1000.0, ua.VariantType.Double))
        w_ro = await write_refusal(two_sigma, ua.Variant(1.0, ua.VariantType.Double))
        seen = False
        for _ in range(50):
            now_mode, now_sp = await mode.read_value(), await manual.read_value()
            if now_mode == "manual" and abs(now_sp - args.setpoint) < 1e-9:
                seen = True
                break
            await asyncio.sleep(0.2)
        out(write_mode=w_mode, write_setpoint=w_sp, write_out_of_range=w_bad,
            write_read_only=w_ro, mode=now_mode, manual_setpoint=now_sp, read_back=seen)

        out(waiting="events")
        wanted = set(args.alarm.split(","))
        seen = lambda: {str(getattr(e, "SourceName", "")) for e in h.events}  # noqa: E731
        await wait_until(lambda: wanted <= seen(), 60)
        evs = [
            {"source": str(e.SourceName), "message": e.Message.Text, "severity": e.Severity}
            for e in h.events
        ]
        out(done="main", connected=True, events=evs)
    finally:
        await c.disconnect()


def main():
    p = argparse.ArgumentParser()
    p.add_argument("step",
                   choices=["probe", "anonymous", "wrongpass", "viewer", "crowd", "main"])
    p.add_argument("--url", required=True)
    p.add_argument("--dir", required=True)
    p.add_argument("--line", required=True)
    p.add_argument("--user", default="")
    p.add_argument("--password", default="")
    p.add_argument("--viewer", default="")
    p.add_argument("--viewer-password", default="")
    p.add_argument("--zone-name", default="Zone_07")
    p.add_argument("--setpoint", type=float, default=42.5)
    p.add_argument("--alarm", default="gauge-stale,heater-node-silent",
                   help="the alarms (comma-separated) main waits for as events")
    p.add_argument("--crowd", type=int, default=8, help="most anonymous sessions tried")
    args = p.parse_args()
    step = {"probe": step_probe, "anonymous": step_anonymous, "wrongpass": step_wrongpass,
            "viewer": step_viewer, "crowd": step_crowd, "main": step_main}[args.step]
    try:
        asyncio.run(asyncio.wait_for(step(args), 180))
    except Exception as e:  # noqa: BLE001 - reported to the test
        out(done=args.step, error=f"{type(e).__name__}: {e}")
        sys.exit(1)


if __name__ == "__main__":
    main()
