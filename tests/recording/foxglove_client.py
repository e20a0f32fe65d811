"""A Foxglove WebSocket protocol client in plain `websockets`, independent of the server's code:
connects to /foxglove with one subprotocol, reads serverInfo and advertise, subscribes to every
channel, decodes the binary message-data frames (opcode 1, subscription id u32 LE, log time
u64 LE, JSON payload), validates each payload against its channel's advertised JSON Schema,
unsubscribes from the state and checks no state follows. Prints `subscribed` once subscribed
(the test then sends commands), then one JSON line.

usage: foxglove_client.py ws://HOST:PORT/foxglove SUBPROTOCOL SECONDS [--origin ORIGIN]
With --origin it only reports whether the handshake was refused (and the HTTP status).
"""

import json
import struct
import sys
import time

import jsonschema
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect


def main(url, subprotocol, seconds, origin=None):
    if origin is not None:
        try:
            with connect(url, subprotocols=[subprotocol], origin=origin, open_timeout=10):
                print(json.dumps({"refused": False}))
        except InvalidStatus as e:
            print(json.dumps({"refused": True, "status": e.response.status_code}))
        return
    out = {"frames": {}, "bad": [], "log_times_increase": True}
    with connect(url, subprotocols=[subprotocol], open_timeout=10, max_size=None) as ws:
        out["subprotocol"] = ws.subprotocol
        info = json.loads(ws.recv(timeout=10))
        adv = json.loads(ws.recv(timeout=10))
        out["server_info"] = info
        channels = {c["id"]: c for c in adv["channels"]}
        out["topics"] = sorted(c["topic"] for c in channels.values())
        validators = {
            cid: jsonschema.validators.validator_for(json.loads(c["schema"]))(
                json.loads(c["schema"])
            )
            for cid, c in channels.items()
        }
        subs = {100 + cid: cid for cid in channels}
        ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [{"id": s, "channelId": c} for s, c in subs.items()],
                }
            )
        )
        print("subscribed", flush=True)
        last_time = {}
        state_sub = next(s for s, c in subs.items() if channels[c]["topic"] == "/pneumarm/state")

        def read_for(duration, counts):
            end = time.monotonic() + duration
            while (left := end - time.monotonic()) > 0:
                try:
                    msg = ws.recv(timeout=left)
                except TimeoutError:
                    break
                if isinstance(msg, str):
                    out.setdefault("status", []).append(json.loads(msg))
                    continue
                op, sub, log_ns = struct.unpack_from("<BIQ", msg)
                payload = json.loads(msg[13:])
                topic = channels[subs[sub]]["topic"]
                if op != 1:
                    out["bad"].append(f"opcode {op}")
                for err in validators[subs[sub]].iter_errors(payload):
                    out["bad"].append(f"{topic}: {err.message}")
                    break
                if topic in last_time and log_ns < last_time[topic]:
                    out["log_times_increase"] = False
                last_time[topic] = log_ns
                counts[topic] = counts.get(topic, 0) + 1
                if topic == "/pneumarm/state":
                    out.setdefault("cycles", []).append(payload["cycle"])
                    out["last_state_time_s"] = payload["time_s"]

        read_for(seconds, out["frames"])
        ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [state_sub]}))
        read_for(0.3, {})  # frames already on their way
        after = {}
        read_for(0.5, after)
        out["state_frames_after_unsubscribe"] = after.get("/pneumarm/state", 0)
    out["cycles"] = out.get("cycles", [])[:3] + out.get("cycles", [])[-3:]
    print(json.dumps(out))


if __name__ == "__main__":
    a = sys.argv[1:]
    origin = a[a.index("--origin") + 1] if "--origin" in a else None
    main(a[0], a[1], float(a[2]), origin)
