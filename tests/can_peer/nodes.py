"""Six CANopen segment nodes emulated from assets/arm.dbc with cantools, over CannelloniBus.

An independent peer for the Rust master: every frame it sends is encoded, and every frame it
receives decoded, by cantools from the DBC; nothing is shared with the Rust codec. Each node
follows the behaviour of docs/can.md: boot-up and heartbeat (20 ms), NMT start/stop/reset, RPDO1
latched and applied at the next SYNC, TPDO1 on every SYNC with a wrapping counter, safe state when
SYNC or the master heartbeat stops. Behind the nodes a first-order arm: pressures follow the
set-points with a lag, the joint angle follows k (p1 - p2).

Usage: nodes.py --udp LOCAL:REMOTE [--duration S] [--kill-heartbeat NODE@S]
Prints JSON lines (events, and a summary at the end) on stdout.
"""

import argparse
import json
import math
import os
import sys
import time

import cantools

sys.path.insert(0, os.path.dirname(__file__))
from cannelloni_bus import CannelloniBus  # noqa: E402

import can  # noqa: E402

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
HEARTBEAT_S = 0.020
MASTER_TIMEOUT_S = 3 * HEARTBEAT_S
SYNC_TIMEOUT_S = 0.100
LAG_S = 0.05
GAIN_DEG_PER_KPA = math.degrees(0.5) / 300.0
STATE = {"boot_up": 0, "stopped": 4, "operational": 5, "pre_operational": 127}


def emit(**event):
    print(json.dumps(event), flush=True)


class Node:
    def __init__(self, db, n):
        self.db, self.n = db, n
        self.tpdo = db.get_message_by_name(f"TPDO1_Node{n}")
        self.hb = db.get_message_by_name(f"Heartbeat_Node{n}")
        self.state = "pre_operational"
        self.boot_pending = True
        self.next_hb = 0.0
        self.heartbeat_on = True
        self.pending = None
        self.applied = (0.0, 0.0, 1)  # kPa, kPa, valve mode (1 = hold)
        self.counter = 0
        self.last_sync = None
        self.last_master_hb = None
        self.operational_since = 0.0
        self.timed_out = False
        self.p_kpa = [150.0, 150.0]
        self.angle_deg = 0.0
        self.held = list(self.p_kpa)
        self.arm_mode = 1

    def valve(self):
        if self.state != "operational" or self.timed_out:
            return 1
        return self.applied[2]

    def frame(self, msg, values):
        return can.Message(arbitration_id=msg.frame_id, is_extended_id=False, data=msg.encode(values))

    def heartbeat(self, state):
        return self.frame(self.hb, {f"HB{self.n}_State": STATE[state]})

    def reset(self):
        self.state, self.boot_pending, self.pending = "pre_operational", True, None
        self.applied, self.timed_out, self.counter, self.last_sync = (0.0, 0.0, 1), False, 0, None

    def on_message(self, now, name, sig, out):
        if name == "NMT" and sig["NMT_Node"] in (0, self.n):
            cmd = int(sig["NMT_Command"])
            if cmd == 1:
                if self.state != "operational":
                    self.operational_since = now
                self.state = "operational"
            elif cmd == 2:
                self.state = "stopped"
            elif cmd == 128:
                self.state = "pre_operational"
            elif cmd in (129, 130):
                self.reset()
                self.poll(now, out)
        elif name == "Heartbeat_Master":
            self.last_master_hb = now
        elif name == f"RPDO1_Node{self.n}" and self.state == "operational":
            n = self.n
            self.pending = (sig[f"RPDO1_{n}_Setpoint1"], sig[f"RPDO1_{n}_Setpoint2"], int(sig[f"RPDO1_{n}_ValveMode"]))
        elif name == "SYNC" and self.state == "operational":
            self.last_sync = now
            if self.pending is not None:
                self.applied, self.pending = self.pending, None
            n = self.n
            out.append(
                self.frame(
                    self.tpdo,
                    {
                        f"TPDO1_{n}_Pressure1": round(self.p_kpa[0], 1),
                        f"TPDO1_{n}_Pressure2": round(self.p_kpa[1], 1),
                        f"TPDO1_{n}_Angle": round(self.angle_deg, 2),
                        f"TPDO1_{n}_ValveState": self.valve(),
                        f"TPDO1_{n}_SensorFault": 0,
                        f"TPDO1_{n}_MasterTimeout": int(self.timed_out),
                        f"TPDO1_{n}_Counter": self.counter,
                    },
                )
            )
            self.counter = (self.counter + 1) % 256

    def poll(self, now, out):
        if self.boot_pending:
            self.boot_pending = False
            out.append(self.heartbeat("boot_up"))
            self.next_hb = now + HEARTBEAT_S
        if now >= self.next_hb:
            if self.heartbeat_on:
                out.append(self.heartbeat(self.state))
            self.next_hb = max(self.next_hb + HEARTBEAT_S, now)
        if self.state == "operational" and not self.timed_out:
            hb = max(self.last_master_hb or self.operational_since, self.operational_since)
            sync = max(self.last_sync or self.operational_since, self.operational_since)
            if now - hb > MASTER_TIMEOUT_S or now - sync > SYNC_TIMEOUT_S:
                self.timed_out = True

    def step_arm(self, dt):
        mode = self.valve()
        if mode == 1 and self.arm_mode != 1:
            self.held = list(self.p_kpa)  # hold: the enclosed air stays
        self.arm_mode = mode
        target = [self.applied[0], self.applied[1]] if mode == 0 else (self.held if mode == 1 else [0.0, 0.0])
        a = min(1.0, dt / LAG_S)
        self.p_kpa = list(target)
        goal = GAIN_DEG_PER_KPA * (self.p_kpa[0] - self.p_kpa[1])
        self.angle_deg += a * (goal - self.angle_deg)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--udp", required=True, help="LOCAL_PORT:REMOTE_PORT")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--kill-heartbeat", default=None, help="NODE@SECONDS")
    ap.add_argument("--dbc", default=os.path.join(ROOT, "assets", "arm.dbc"))
    args = ap.parse_args()
    # Nodes keep time on their own microcontrollers; here they share a loaded machine, so ask for
    # the real-time priority the Rust nodes and the server's control thread ask for (needs the
    # privilege; without it the peer runs as is).
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
    except (AttributeError, PermissionError, OSError) as e:
        print(f"nodes.py: normal priority ({e})", file=sys.stderr)
    local, remote = (int(p) for p in args.udp.split(":"))
    db = cantools.database.load_file(args.dbc)
    nodes = [Node(db, n) for n in range(1, 7)]
    bus = CannelloniBus(local_port=local, remote_port=remote)
    kill = None
    if args.kill_heartbeat:
        k, s = args.kill_heartbeat.split("@")
        kill = (int(k), float(s))
    stats = {"sync": 0, "rpdo": 0, "nmt": 0, "master_heartbeat": 0, "undecodable": 0, "clamp_violations": 0}
    sync_times, last_modes, all_safe_reported = [], [n.valve() for n in nodes], False
    kill_time = None
    t0 = time.monotonic()
    last_step = t0
    emit(event="started", channel=bus.channel_info)
    def handle(msg, now, out):
        try:
            dbmsg = db.get_message_by_frame_id(msg.arbitration_id)
            sig = dbmsg.decode(msg.data, decode_choices=False)
        except (KeyError, ValueError, cantools.database.errors.DecodeError):
            stats["undecodable"] += 1
            return
        name = dbmsg.name
        if name == "SYNC":
            stats["sync"] += 1
            sync_times.append(now)
        elif name.startswith("RPDO1"):
            stats["rpdo"] += 1
            n = name[-1]
            if max(sig[f"RPDO1_{n}_Setpoint1"], sig[f"RPDO1_{n}_Setpoint2"]) > 600.0:
                stats["clamp_violations"] += 1
        elif name == "NMT":
            stats["nmt"] += 1
        elif name == "Heartbeat_Master":
            stats["master_heartbeat"] += 1
        for node in nodes:
            node.on_message(now, name, sig, out)

    # Gaps between two turns of the loop longer than a heartbeat period: this process did not
    # run (the machine's load), so its nodes' heartbeats stopped meanwhile.
    last_turn, stalls, longest_turn = t0, [], 0.0
    try:
        while time.monotonic() - t0 < args.duration:
            turn = time.monotonic()
            longest_turn = max(longest_turn, turn - last_turn)
            if turn - last_turn > HEARTBEAT_S:
                stalls.append([round(last_turn - t0, 3), round(1e3 * (turn - last_turn), 1)])
            last_turn = turn
            out = []
            # Take in everything that has arrived before the timers run: after a stall of this
            # process the socket holds the master's heartbeats and SYNCs.
            timeout = 0.001
            while True:
                msg = bus.recv(timeout=timeout)
                timeout = 0.0
                if msg is None:
                    break
                now = time.monotonic()
                handle(msg, now, out)
            now = time.monotonic()
            if now - last_step >= 0.001:
                for node in nodes:
                    node.poll(now, out)
                    node.step_arm(now - last_step)
                last_step = now
            if kill and kill_time is None and now - t0 >= kill[1]:
                nodes[kill[0] - 1].heartbeat_on = False
                kill_time = now
                emit(event="heartbeat_killed", node=kill[0], t_s=now - t0)
            for i, node in enumerate(nodes):
                mode = node.valve()
                if mode != last_modes[i]:
                    last_modes[i] = mode
                    emit(event="valve", node=i + 1, mode=mode, t_s=now - t0)
            if kill_time is not None and not all_safe_reported and all(m != 0 for m in last_modes):
                all_safe_reported = True
                emit(event="all_safe", after_kill_ms=1e3 * (now - kill_time))
            bus.send_batch(out)
    finally:
        periods = [b - a for a, b in zip(sync_times, sync_times[1:])]
        stats["sync_period_mean_ms"] = 1e3 * sum(periods) / len(periods) if periods else None
        stats["malformed_datagrams"] = bus.malformed
        stats["stalls_s_ms"] = stalls
        stats["longest_turn_ms"] = round(1e3 * longest_turn, 1)
        stats["angles_deg"] = [round(n.angle_deg, 3) for n in nodes]
        stats["pressures_kpa"] = [[round(p, 1) for p in n.p_kpa] for n in nodes]
        emit(event="summary", **stats)
        bus.shutdown()


if __name__ == "__main__":
    main()
