"""Soak: CLIENTS asyncua clients (Basic256Sha256 SignAndEncrypt, a user each session)
subscribed to ResultReady on the VisionSystem, one more client starting one job a second
for SECONDS; at the end every subscriber must have seen every job's ResultReady (no
missed event). The server's resident memory (VmRSS of --server-pid) is sampled every 10 s
and printed, and must stay within two bounds (docs/opcua.md "Tests"): over the whole run
it grows by at most --rss-growth-kb from the first sample (taken with every client
connected and subscribed); from --warm-s on (the result store, `model.results-kept` = 64
at one job a second, is full by then) by at most --rss-late-growth-kb. With
--token-lifetime-ms every client asks for that secure channel token lifetime (asyncua
renews at 75 % of it), and --min-renewals fails the run unless every client renewed its
channel that often (its last token id, printed, is one more than its renewals). Run by
tests/tests/opcua.rs (the soak and the renewal test, ignored; docs/benchmarks.md)."""

import argparse
import asyncio
import sys
import time

from asyncua import Client, ua

MV = "http://opcfoundation.org/UA/MachineVision"
OWN = "urn:dcspose:vision-system"


def token_id(c):
    """The client's current secure channel token id: the server numbers a channel's tokens
    1, 2, .. (async-opcua), so this is one more than the renewals it has made."""
    try:
        return c.uaclient.protocol._connection.security_token.TokenId
    except AttributeError:
        return -1


def rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return -1


class Seen:
    def __init__(self, mv):
        self.mv = mv
        self.jobs = set()

    def event_notification(self, event):
        job = getattr(getattr(event, "JobId", None), "Id", None)
        if job is not None and event.EventType == ua.NodeId(1024, self.mv):
            self.jobs.add(job)

    def datachange_notification(self, node, val, data):
        pass


async def connect(args):
    c = Client(args.url, timeout=10)
    if args.token_lifetime_ms:
        # The secure channel token lifetime the client asks for (asyncua's default is an
        # hour, which the server revises to its 300 s); asyncua renews at 75 % of it.
        c.secure_channel_timeout = args.token_lifetime_ms
    c.application_uri = args.client_uri
    c.set_user(args.user)
    c.set_password(args.password)
    await c.set_security_string(
        f"Basic256Sha256,SignAndEncrypt,{args.client_cert},{args.client_key},{args.server_cert}")
    await c.connect()
    await c.load_data_type_definitions()
    return c


async def main(args):
    subs = []
    for _ in range(args.clients):
        c = await connect(args)
        mv = await c.get_namespace_index(MV)
        own = await c.get_namespace_index(OWN)
        vs = await c.nodes.objects.get_child([f"{own}:VisionSystem"])
        rr = await c.nodes.root.get_child(
            ["0:Types", "0:EventTypes", "0:BaseEventType", f"{mv}:ResultReadyEventType"])
        seen = Seen(mv)
        sub = await c.create_subscription(100, seen)
        await sub.subscribe_events(vs, rr, queuesize=100, where_clause_generation=False)
        subs.append((c, seen))
    d = await connect(args)
    mv = await d.get_namespace_index(MV)
    own = await d.get_namespace_index(OWN)
    vs = await d.nodes.objects.get_child([f"{own}:VisionSystem"])
    am = await vs.get_child([f"{mv}:VisionStateMachine", f"{mv}:AutomaticModeStateMachine"])
    state = await am.get_child(["0:CurrentState"])
    started = []
    t0 = time.monotonic()
    rss = [(0, rss_kb(args.server_pid))]
    print(f"RSS t=0 kb={rss[0][1]}", flush=True)
    box = [int(v) for v in args.box.split(",")]
    n = 0
    while time.monotonic() - t0 < args.seconds:
        n += 1
        while (await state.read_value()).Text != "Ready":
            await asyncio.sleep(0.01)
        out = await am.call_method(
            f"{mv}:StartSingleJob", ua.MeasIdDataType(Id=f"soak-{n}"), ua.PartIdDataType(Id=""),
            ua.RecipeIdExternalDataType(Id=args.part), ua.ProductIdDataType(Id=""),
            [ua.KeyValuePair(Key=ua.QualifiedName("box", 0), Value=ua.Variant(box, ua.VariantType.Int32))])
        started.append(out[0].Id)
        next_t = t0 + n
        if int(time.monotonic() - t0) // 10 > (len(rss) - 1):
            t = int(time.monotonic() - t0)
            rss.append((t, rss_kb(args.server_pid)))
            print(f"RSS t={t} kb={rss[-1][1]}", flush=True)
        await asyncio.sleep(max(0.0, next_t - time.monotonic()))
    # Let the last results arrive (publishing interval 100 ms; hang guard 30 s).
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not all(set(started) <= s.jobs for _, s in subs):
        await asyncio.sleep(0.1)
    missed = [sorted(set(started) - s.jobs, key=int) for _, s in subs]
    rss.append((int(time.monotonic() - t0), rss_kb(args.server_pid)))
    print(f"RSS t={rss[-1][0]} kb={rss[-1][1]}", flush=True)
    growth = max(k for _, k in rss) - rss[0][1]
    late = [k for t, k in rss if t >= args.warm_s]
    late_growth = max(late) - late[0] if len(late) > 1 else 0
    print(f"RSS growth_kb={growth} (bound {args.rss_growth_kb}) late_growth_kb={late_growth} "
          f"from t>={args.warm_s}s over {len(late)} samples (bound {args.rss_late_growth_kb})", flush=True)
    print(f"SOAK clients={args.clients} jobs={len(started)} seconds={args.seconds} "
          f"missed={sum(len(m) for m in missed)} rss_first_kb={rss[0][1]} rss_max_kb={max(k for _, k in rss)} "
          f"rss_last_kb={rss[-1][1]}", flush=True)
    clients = [c for c, _ in subs] + [d]
    tokens = [token_id(c) for c in clients]
    print(f"TOKENS ids={tokens} (renewals = id - 1; subscribers, then the job client)", flush=True)
    for c in clients:
        try:
            await c.disconnect()
        except Exception as e:  # a channel the server closed: reported by the checks below
            print(f"disconnect: {e!r}", file=sys.stderr)
    if any(missed):
        print(f"missed: {missed}", file=sys.stderr)
        sys.exit(1)
    if args.min_renewals and min(tokens) - 1 < args.min_renewals:
        print(f"a client renewed its channel fewer than {args.min_renewals} times: {tokens}",
              file=sys.stderr)
        sys.exit(1)
    if growth > args.rss_growth_kb or late_growth > args.rss_late_growth_kb:
        print(f"memory grew beyond its bound: {rss}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    for a in ("url", "server-cert", "client-cert", "client-key", "client-uri", "user", "password",
              "part", "box"):
        p.add_argument(f"--{a}", required=True)
    # Passed to every script (tests/tests/opcua.rs); the soak's sessions use the password.
    p.add_argument("--user-cert")
    p.add_argument("--user-key")
    p.add_argument("--server-pid", type=int, required=True)
    p.add_argument("--clients", type=int, default=8)
    p.add_argument("--seconds", type=int, default=60)
    p.add_argument("--rss-growth-kb", type=int, default=4096)
    p.add_argument("--rss-late-growth-kb", type=int, default=1024)
    p.add_argument("--warm-s", type=int, default=120)
    p.add_argument("--token-lifetime-ms", type=int, default=0,
                   help="secure channel token lifetime to request (0: asyncua's default)")
    p.add_argument("--min-renewals", type=int, default=0,
                   help="fail unless every client renewed its channel at least this often")
    asyncio.run(main(p.parse_args()))
