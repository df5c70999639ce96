#!/usr/bin/env python3
"""Example PLC bridge for dcsposed (Python standard library only).

Connects to the daemon's Unix socket, subscribes to results and hands each one to
`forward()`, where a real bridge would write the PLC's registers (Modbus/TCP, OPC UA,
EtherNet/IP, ...). Reconnects when the daemon restarts; after a reconnect it fetches the
results it missed by sequence number, so no result is lost while the journal keeps it.

    python3 tools/plc_bridge_example.py --socket /run/dcspose/dcsposed.sock
    python3 tools/plc_bridge_example.py --trigger --part obj_05    # one trigger, then exit
    python3 tools/plc_bridge_example.py --trigger --flange 500,0,300,0,180,0   # eye-in-hand

With a `[robot]` section in the daemon's config (docs/robot.md) a pose result also has the
part's pose in the robot base frame (`base`) and its grasps as tool poses (`grasps`, best
first: the first is the one to pick with), in the robot's units and convention, which
`status` names (`robot`); or `base_error` saying why there is none (`no_flange`: an
eye-in-hand cell needs the trigger's flange pose).

Protocol: docs/protocol.md (newline-delimited JSON, version 1).
"""
import argparse
import json
import socket
import sys
import time


def numbers(xs, digits=1):
    return "(" + ", ".join(f"{x:.{digits}f}" for x in xs) + ")"


def units(cell):
    """The robot's units from `status`'s `robot` (`None`: not known)."""
    if not cell:
        return "", ""
    return f" {cell['length_unit']}", f" {cell['convention']} {cell['angle_unit']}"


def describe(result, cell=None):
    """The lines `forward()` prints for one result; `cell` is `status`'s `robot`."""
    if result["status"] == "failed":
        return [f"#{result['seq']}: failed ({result['reason']})"]
    t = result["pose"]["t"]
    lines = [f"#{result['seq']}: {result['status']} part={result['part']} "
             f"score={result['score']:.3f} t={numbers(t)} mm (camera)"]
    length, angle = units(cell)
    base = result.get("base")
    if base:
        lines.append(f"  base: position={numbers(base['position'], 3)}{length} "
                     f"orientation={numbers(base['orientation'], 3)}{angle}")
    if result.get("base_error"):
        lines.append(f"  no base pose: {result['base_error']}")
    for g in result.get("grasps") or []:
        lines.append(f"  grasp {g['id']} (priority {g['priority']}, symmetry {g['symmetry']}): "
                     f"position={numbers(g['position'], 3)}{length} "
                     f"orientation={numbers(g['orientation'], 3)}{angle} "
                     f"approach={numbers(g['approach'], 3)}")
    if "base" in result and not result.get("grasps") and not result.get("base_error"):
        lines.append("  no grasp (none configured for the part, or none within the tilt)")
    return lines


def forward(result, cell=None):
    """Replace with the PLC write: `base` (or the first grasp) is what a robot picks with.
    Here: print the result."""
    for line in describe(result, cell):
        print(line)


class Client:
    """One connection: send a request line, read reply and event lines."""

    def __init__(self, path, timeout=None):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout)
        self.sock.connect(path)
        self.file = self.sock.makefile("r", encoding="utf-8")
        self.next_id = 0

    def request(self, cmd, **fields):
        """Send one request and return its reply; events read meanwhile are queued."""
        self.next_id += 1
        msg = {"v": 1, "id": self.next_id, "cmd": cmd, **fields}
        self.sock.sendall((json.dumps(msg) + "\n").encode())
        self.pending = getattr(self, "pending", [])
        while True:
            line = self.read()
            if "event" in line:
                self.pending.append(line)
            elif line.get("id") == self.next_id or line.get("id") is None:
                if not line["ok"]:
                    raise RuntimeError(f"{cmd}: {line['error']['code']}: {line['error']['message']}")
                return line

    def read(self):
        line = self.file.readline()
        if not line:
            raise ConnectionError("daemon closed the connection")
        return json.loads(line)

    def events(self):
        """Yield pushed events forever (queued ones first)."""
        while getattr(self, "pending", []):
            yield self.pending.pop(0)
        while True:
            yield self.read()


def bridge(path):
    last_seq = None  # newest result forwarded
    while True:
        try:
            c = Client(path)
            cell = c.request("status")["status"].get("robot")
            reply = c.request("subscribe")
            # Catch up on results given while we were away (restart, network blip).
            if last_seq is not None:
                for seq in range(last_seq + 1, reply["next_seq"]):
                    try:
                        forward(c.request("get", seq=seq)["result"], cell)
                        last_seq = seq
                    except RuntimeError as e:  # no longer journalled
                        print(f"missed #{seq}: {e}", file=sys.stderr)
            for ev in c.events():
                if ev["event"] == "result":
                    forward(ev["result"], cell)
                    last_seq = ev["result"]["seq"]
                elif ev["event"] == "lagged":
                    # We were too slow and the daemon skipped results: fetch them by number.
                    print(f"lagged: {ev['skipped']} results skipped", file=sys.stderr)
        except (OSError, ConnectionError) as e:
            print(f"dcsposed unavailable ({e}); retrying in 1 s", file=sys.stderr)
            time.sleep(1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--socket", default="/run/dcspose/dcsposed.sock")
    ap.add_argument("--trigger", action="store_true", help="trigger once, print the result, exit")
    ap.add_argument("--part")
    ap.add_argument("--flange", help="with --trigger: the robot's flange pose x,y,z,o1,o2,o3[,o4] "
                    "in its units and convention (eye-in-hand cells)")
    args = ap.parse_args()
    if args.trigger:
        fields = {"wait": True}
        if args.part:
            fields["part"] = args.part
        if args.flange:
            v = [float(x) for x in args.flange.split(",")]
            if len(v) not in (6, 7):
                ap.error("--flange takes 6 or 7 numbers: x,y,z,o1,o2,o3[,o4]")
            fields["flange"] = {"position": v[:3], "orientation": v[3:]}
        c = Client(args.socket, timeout=30)
        cell = c.request("status")["status"].get("robot")
        forward(c.request("trigger", **fields)["result"], cell)
    else:
        bridge(args.socket)


if __name__ == "__main__":
    main()
