#!/usr/bin/env python3
"""A live table of a mag run, read over Zenoh from Python (pip install eclipse-zenoh==1.10.2).

Every process of a run publishes its metrics as JSON on mag/<run>/metrics/<role>/<id> and holds a
liveliness token on mag/<run>/member/<role>/<id>/<incarnation> while it is up; nothing else is
needed to follow a run from any language with a Zenoh binding. This script prints the newest
metrics of each process and the members of each role every few seconds, and leaves when the
run ends (the learner said "stopping" in its metrics on learner/0, then its token went) or after
--duration.

    python3 examples/monitor.py --run r1 --connect tcp/10.0.0.1:7447
    python3 examples/monitor.py --run r1 --config certs/monitor/monitor.json5 --mode client --connect quic/10.0.0.1:7447

The last line it prints names every metrics key and member it saw, for scripts and tests:
    seen metrics: actor/0 discriminator/0 learner/0 learner/1; members: actor=2 discriminator=1 learner=1
"""

import argparse
import json
import sys
import threading
import time

import zenoh

COLUMNS = ["env_steps", "sps", "episodes", "episodic_return", "capture_rate", "policy_version"]


def cell(value):
    if isinstance(value, bool) or value is None:
        return "-" if value is None else str(value).lower()
    if isinstance(value, (int, float)):
        return f"{value:.0f}" if float(value).is_integer() else f"{value:.3f}"
    return "-"


class Run:
    """What the subscribers have seen, shared with the printing loop."""

    def __init__(self, run):
        self.run = run
        self.lock = threading.Lock()
        self.metrics = {}  # "role/id" -> newest JSON document
        self.members = {}  # "role/id/incarnation" -> alive
        self.ever = set()  # every member key seen
        self.ended = None  # why the run is over, once it is

    def on_metrics(self, sample):
        name = str(sample.key_expr).split("/metrics/", 1)[-1]
        try:
            doc = json.loads(sample.payload.to_bytes())
        except ValueError as e:
            print(f"metrics on {sample.key_expr} are not JSON: {e}", file=sys.stderr)
            return
        with self.lock:
            self.metrics[name] = doc

    def on_member(self, sample):
        name = str(sample.key_expr).split("/member/", 1)[-1]
        alive = sample.kind == zenoh.SampleKind.PUT
        with self.lock:
            self.members[name] = alive
            self.ever.add(name)
            if not alive and name.startswith("learner/") and self.metrics.get("learner/0", {}).get("stopping"):
                trained = self.metrics.get("learner/1", {})
                self.ended = "the learner stopped the run and left ({} env steps, policy version {})".format(
                    cell(trained.get("env_steps")), cell(trained.get("policy_version"))
                )

    def table(self, elapsed):
        with self.lock:
            rows = [[name] + [cell(doc.get(c)) for c in COLUMNS] for name, doc in sorted(self.metrics.items())]
            alive = {}
            for name, up in self.members.items():
                if up:
                    role = name.split("/", 1)[0]
                    alive[role] = alive.get(role, 0) + 1
        head = ["process"] + COLUMNS
        widths = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
        lines = [f"run {self.run} at {elapsed:.0f} s; members up: " + (" ".join(f"{r}={n}" for r, n in sorted(alive.items())) or "none")]
        for r in [head] + rows:
            lines.append("  ".join(v.rjust(w) for v, w in zip(r, widths)))
        return "\n".join(lines)

    def seen(self):
        with self.lock:
            roles = {}
            for name in self.ever:
                role = name.split("/", 1)[0]
                roles[role] = roles.get(role, 0) + 1
            return "seen metrics: {}; members: {}".format(
                " ".join(sorted(self.metrics)) or "none",
                " ".join(f"{r}={n}" for r, n in sorted(roles.items())) or "none",
            )


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="the run id (mag train: --run, default 'train')")
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="a Zenoh endpoint of the run")
    p.add_argument("--mode", default="peer", choices=["peer", "client"], help="Zenoh mode")
    p.add_argument("--every", type=float, default=2.0, help="seconds between tables")
    p.add_argument("--duration", type=float, default=0.0, help="leave after this many seconds (0: when the run ends)")
    p.add_argument(
        "--config",
        help="a Zenoh config file applied first: for a secure run, `mag certs`' monitor.json5 "
        "(QUIC with the monitor's certificate and password; then --mode client --connect quic/HOST:PORT)",
    )
    args = p.parse_args()

    conf = zenoh.Config.from_file(args.config) if args.config else zenoh.Config()
    conf.insert_json5("mode", json.dumps(args.mode))
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    # The run's processes are found through the endpoint, not by multicast on the LAN.
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([]))
    run = Run(args.run)
    started = time.monotonic()
    with zenoh.open(conf) as session:
        session.declare_subscriber(f"mag/{args.run}/metrics/**", run.on_metrics)
        session.liveliness().declare_subscriber(f"mag/{args.run}/member/**", run.on_member, history=True)
        try:
            while True:
                time.sleep(args.every)
                elapsed = time.monotonic() - started
                print(run.table(elapsed), flush=True)
                if run.ended:
                    print(f"run {args.run} ended: {run.ended}", flush=True)
                    break
                if args.duration > 0 and elapsed >= args.duration:
                    print(f"leaving after {args.duration:.0f} s", flush=True)
                    break
        except KeyboardInterrupt:
            pass
    print(run.seen(), flush=True)


if __name__ == "__main__":
    main()
