#!/usr/bin/env python3
"""A PLC that no one here wrote: pymodbus drives dcspose-bridge as docs/modbus.md says.

For each polling period (--poll-ms, default 100 and 500) it sends
  * back-to-back commands: the next command the moment the previous one's answer is seen;
  * overlapping commands: two commands written a few milliseconds apart, so the second
    arrives while the first is measured;
and on every poll it reads the result block (100-...) and the answer log (500-563). It
checks, as a PLC programmer would rely on:
  * each command's answer is found (in the answer log, or as result-for-command 110),
    exactly one answer per command;
  * answers are published in command order (their data-ready values rise with the
    command counter);
  * the acknowledge counter (100) never goes backwards;
  * an overlapping command is answered busy (reason 1) by the bridge: origin 2 and
    sequence number 0xFFFFFFFF, never 0; the measured command keeps its result block
    (110 = its counter, status ok, its slot) so its pose can still be read.
  * slot 0's picks are in range: flags (+18) use bit 0 only, visible (+19) is 0..1000.
Exits non-zero with a message on the first violation. Used by scripts/plc_test.sh.
"""

import argparse
import sys
import time

from pymodbus.client import ModbusTcpClient

ACK, DATA_READY, SEQ, STATUS, REASON, COUNT, RESULT_CMD, ORIGIN = 100, 104, 105, 107, 108, 109, 110, 112
SLOTS = 120
LOG, LOG_LEN, LOG_ENTRY = 500, 8, 8
BRIDGE_SEQ = 0xFFFFFFFF
OK, FAILED, BUSY = 1, 3, 1
ORIGIN_DAEMON, ORIGIN_BRIDGE = 1, 2


def fail(msg):
    print(f"plc_pymodbus.py: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


class Plc:
    def __init__(self, host, port, slots):
        self.c = ModbusTcpClient(host, port=port, timeout=5)
        if not self.c.connect():
            fail(f"cannot connect to {host}:{port}")
        self.slots = slots
        self.counter = self.read(ACK, 1)[0]
        self.last_ack = self.counter
        self.answers = {}  # command counter -> answer dict (first seen)
        self.polls = 0

    def read(self, addr, n):
        r = self.c.read_holding_registers(addr, count=n)
        if r.isError():
            fail(f"read {addr}+{n}: {r}")
        return r.registers

    def write(self, value):
        r = self.c.write_register(0, value)
        if r.isError():
            fail(f"write command {value}: {r}")

    def next_counter(self):
        self.counter = (self.counter + 1) % 65536 or 1  # 0 is skipped (docs/modbus.md)
        return self.counter

    def poll(self):
        """One PLC scan: the result block and the answer log."""
        self.polls += 1
        block = self.read(ACK, SLOTS + 20 * self.slots - ACK)
        log = self.read(LOG, LOG_LEN * LOG_ENTRY)
        ack = block[0]
        if (ack - self.last_ack) % 65536 >= 32768:
            fail(f"the acknowledge counter went back from {self.last_ack} to {ack}")
        self.last_ack = ack
        for k in range(LOG_LEN):
            e = log[k * LOG_ENTRY:(k + 1) * LOG_ENTRY]
            if e[7] == 0:  # origin 0: empty entry
                continue
            a = {"cmd": e[0], "ready": e[1], "seq": (e[2] << 16) | e[3], "status": e[4],
                 "reason": e[5], "count": e[6], "origin": e[7]}
            old = self.answers.get(a["cmd"])
            if old is not None and old["ready"] != a["ready"]:
                fail(f"command {a['cmd']} answered twice: {old} and {a}")
            self.answers.setdefault(a["cmd"], a)
        return block

    def wait_answers(self, cmds, poll_s, limit_s=20.0):
        t0 = time.monotonic()
        while True:
            block = self.poll()
            if all(c in self.answers for c in cmds):
                return block
            if time.monotonic() - t0 > limit_s:
                fail(f"no answer for {[c for c in cmds if c not in self.answers]} within {limit_s} s")
            time.sleep(poll_s)

    def wait_idle(self, poll_s):
        while self.read(102, 1)[0] != 0:
            time.sleep(poll_s)


def check_order(answers, cmds):
    readies = [answers[c]["ready"] for c in cmds]
    if readies != sorted(readies) or len(set(readies)) != len(readies):
        fail(f"answers not in command order: commands {cmds} have data-ready {readies}")


def run(plc, poll_ms, n_back, n_overlap, delay_ms):
    poll = poll_ms / 1000.0
    plc.wait_idle(poll)
    # Back to back: the next command as soon as the previous answer is seen.
    cmds = []
    for _ in range(n_back):
        c = plc.next_counter()
        plc.write(c)
        plc.wait_answers([c], poll)
        cmds.append(c)
    check_order(plc.answers, cmds)
    back = [plc.answers[c] for c in cmds]
    for a in back:
        if a["origin"] == ORIGIN_BRIDGE and a["seq"] != BRIDGE_SEQ:
            fail(f"a bridge-made answer with seq {a['seq']}: {a}")
        if a["origin"] == ORIGIN_DAEMON and a["seq"] == BRIDGE_SEQ:
            fail(f"a daemon answer with the bridge's seq: {a}")
    # Overlapping: the second command a few ms after the first.
    pairs = []
    for _ in range(n_overlap):
        plc.wait_idle(poll)
        first = plc.next_counter()
        plc.write(first)
        time.sleep(delay_ms / 1000.0)
        second = plc.next_counter()
        plc.write(second)
        block = plc.wait_answers([first, second], poll)
        a, b = plc.answers[first], plc.answers[second]
        check_order(plc.answers, [first, second])
        if a["origin"] != ORIGIN_DAEMON or a["status"] != OK:
            fail(f"the measured command {first} has no ok result from the daemon: {a}")
        if (b["origin"], b["status"], b["reason"], b["seq"]) != (ORIGIN_BRIDGE, FAILED, BUSY, BRIDGE_SEQ):
            fail(f"the overlapping command {second} is not the bridge's busy answer: {b}")
        # The result block still holds the measured command, with its slot.
        got = (block[RESULT_CMD - ACK], block[STATUS - ACK], block[ORIGIN - ACK], block[COUNT - ACK])
        if got != (first, OK, ORIGIN_DAEMON, a["count"]) or a["count"] < 1:
            fail(f"the result block does not hold command {first}'s result: (110, 107, 112, 109) = {got}")
        # Slot 0's picks: flags with only bit 0 (pickable) in use, visible per mille.
        flags, visible = block[SLOTS - ACK + 18], block[SLOTS - ACK + 19]
        if flags & ~1 or visible > 1000:
            fail(f"slot 0's picks (+18 flags, +19 visible) out of range: {flags}, {visible}")
        if block[ACK - ACK] != second:
            fail(f"acknowledge {block[0]} after both commands, expected {second}")
        pairs.append((first, second))
    kinds = {}
    for a in back:
        kinds[a["status"]] = kinds.get(a["status"], 0) + 1
    print(f"poll {poll_ms} ms: {n_back} back-to-back commands answered (status counts {kinds}), "
          f"{n_overlap} overlapping pairs answered in order (measured ok, second busy from "
          f"the bridge), acknowledge never went back; {plc.polls} polls so far")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--slots", type=int, default=1)
    ap.add_argument("--poll-ms", type=int, nargs="+", default=[100, 500])
    ap.add_argument("--back-to-back", type=int, default=4)
    ap.add_argument("--overlapping", type=int, default=3)
    ap.add_argument("--overlap-delay-ms", type=int, default=5)
    args = ap.parse_args()
    plc = Plc(args.host, args.port, args.slots)
    for p in args.poll_ms:
        run(plc, p, args.back_to_back, args.overlapping, args.overlap_delay_ms)
    print("plc_pymodbus.py: OK")


if __name__ == "__main__":
    main()
