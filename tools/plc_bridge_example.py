#!/usr/bin/env python3
"""Example PLC bridge for dcsposed (Python standard library only).

Connects to the daemon's Unix socket, subscribes to results and hands each one to
`forward()`, where a real bridge would write the PLC's registers (Modbus/TCP, OPC UA,
EtherNet/IP, ...). Reconnects when the daemon restarts; after a reconnect it fetches the
results it missed by sequence number, so no result is lost while the journal keeps it.

    python3 tools/plc_bridge_example.py --socket /run/dcspose/dcsposed.sock
    python3 tools/plc_bridge_example.py --trigger --part obj_05    # one trigger, then exit

Protocol: docs/protocol.md (newline-delimited JSON, version 1).
"""
import argparse
import json
import socket
import sys
import time


def forward(result):
    """Replace with the PLC write. Here: print one line per result."""
    if result["status"] == "failed":
        print(f"#{result['seq']}: failed ({result['reason']})")
    else:
        t = result["pose"]["t"]
        print(f"#{result['seq']}: {result['status']} part={result['part']} "
              f"score={result['score']:.3f} t=({t[0]:.1f}, {t[1]:.1f}, {t[2]:.1f}) mm")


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
            reply = c.request("subscribe")
            # Catch up on results given while we were away (restart, network blip).
            if last_seq is not None:
                for seq in range(last_seq + 1, reply["next_seq"]):
                    try:
                        forward(c.request("get", seq=seq)["result"])
                        last_seq = seq
                    except RuntimeError as e:  # no longer journalled
                        print(f"missed #{seq}: {e}", file=sys.stderr)
            for ev in c.events():
                if ev["event"] == "result":
                    forward(ev["result"])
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
    args = ap.parse_args()
    if args.trigger:
        fields = {"wait": True}
        if args.part:
            fields["part"] = args.part
        forward(Client(args.socket, timeout=30).request("trigger", **fields)["result"])
    else:
        bridge(args.socket)


if __name__ == "__main__":
    main()
