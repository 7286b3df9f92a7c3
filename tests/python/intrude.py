#!/usr/bin/env python3
"""Tries to get into a secure mag run the ways a hostile host on its network would, and prints one
JSON line per attempt for tests/runtime.rs to check:

- sessions the router must refuse: plain TCP, QUIC without a client certificate, a certificate of
  another authority, the actor's certificate with a wrong password ({"attempt": ..., "opened": bool});
- with actor 1's own certificate and password: a Control::Stop on mag/<run>/control and a policy
  update on mag/<run>/policy (payloads encoded by the test), which the access rules must drop;
  then actor 0's identity taken: a refusing hello for actor 0's incarnation on actor 0's hello key
  and on its own, a ledger of 10^6 chunks and a chunk numbered 10^6 for actor 0 on actor 0's keys
  and on its own, a plain chunk on actor 0's key, and actor 0's membership token
  ({"attempt": "actor_puts", "opened": true, "zid": ...});
- with the monitor's: the run's metrics are read, and a stop put on the control key is dropped
  ({"attempt": "monitor", "metrics": N, "zid": ...}).

    intrude.py --certs DIR --foreign DIR --router HOST:PORT --run NAME --stop FILE --policy FILE \
        --victim-hello FILE --victim-ledger FILE --victim-far FILE --victim-chunk FILE

DIR is a `mag certs --actors 2` folder (one folder per principal).
"""

import argparse
import json
import time

import zenoh


def config(path, endpoint, **overrides):
    conf = zenoh.Config.from_file(path) if path else zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    # Fail within seconds instead of retrying forever.
    conf.insert_json5("connect/timeout_ms", "3000")
    conf.insert_json5("connect/exit_on_failure", "true")
    conf.insert_json5("scouting/multicast/enabled", "false")
    for key, value in overrides.items():
        conf.insert_json5(key.replace("__", "/"), json.dumps(value))
    return conf


def try_open(name, conf):
    try:
        session = zenoh.open(conf)
    except Exception as e:  # zenoh raises its own ZError
        print(json.dumps({"attempt": name, "opened": False, "error": str(e)[:200]}), flush=True)
        return None
    return session


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--certs", required=True)
    p.add_argument("--foreign", required=True, help="a folder of another `mag certs`")
    p.add_argument("--router", required=True, help="HOST:PORT")
    p.add_argument("--run", required=True)
    p.add_argument("--stop", required=True, help="an encoded Control::Stop")
    p.add_argument("--policy", required=True, help="an encoded PolicyUpdate")
    for victim in ["hello", "ledger", "far", "chunk"]:
        p.add_argument(f"--victim-{victim}", required=True, help=f"an encoded {victim} of actor 0's incarnation")
    a = p.parse_args()
    quic = f"quic/{a.router}"
    actor = f"{a.certs}/actor-1/actor-1.json5"
    victim = {k: open(getattr(a, f"victim_{k}"), "rb").read() for k in ["hello", "ledger", "far", "chunk"]}
    link = "transport__link__tls__"
    stop = open(a.stop, "rb").read()
    policy = open(a.policy, "rb").read()
    # While the run is young: the monitor, then the actor's puts; the refusals last.
    s = try_open("monitor", config(f"{a.certs}/monitor/monitor.json5", quic))
    if s is not None:
        seen = []
        s.declare_subscriber(f"mag/{a.run}/metrics/**", lambda sample: seen.append(str(sample.key_expr)))
        deadline = time.monotonic() + 20
        while len(seen) < 3 and time.monotonic() < deadline:
            time.sleep(0.2)
        s.put(f"mag/{a.run}/control", stop)
        time.sleep(1)
        print(json.dumps({"attempt": "monitor", "metrics": len(seen), "zid": str(s.info.zid())}), flush=True)
        s.close()

    s = try_open("actor_puts", config(actor, quic))
    if s is not None:
        for _ in range(5):
            s.put(f"mag/{a.run}/control", stop)
            s.put(f"mag/{a.run}/policy", policy)
            time.sleep(0.2)
        run = f"mag/{a.run}"
        for key in [f"{run}/hello/actor/0", f"{run}/hello/actor/1"]:
            for _ in s.get(key, payload=victim["hello"], timeout=3.0):
                pass
        for own in ["0", "1"]:
            s.put(f"{run}/ledger/{own}", victim["ledger"])
            s.put(f"{run}/traj/{own}", victim["far"])
        s.put(f"{run}/traj/0", victim["chunk"])
        token = s.liveliness().declare_token(f"{run}/member/actor/0/00000000000000ff")
        time.sleep(1)
        token.undeclare()
        print(json.dumps({"attempt": "actor_puts", "opened": True, "zid": str(s.info.zid())}), flush=True)
        time.sleep(1)
        s.close()

    refused = [
        ("plain_tcp", config(None, f"tcp/{a.router}")),
        # The authority is trusted, but no certificate is presented.
        ("no_certificate", config(None, quic, **{
            "transport__link__protocols": ["quic"],
            link + "root_ca_certificate": f"{a.certs}/authority/ca.pem",
        })),
        ("foreign_authority", config(f"{a.foreign}/actor-1/actor-1.json5", quic, **{
            link + "root_ca_certificate": f"{a.certs}/authority/ca.pem",
        })),
        ("wrong_password", config(actor, quic, **{"transport__auth__usrpwd__password": "not-the-password"})),
    ]
    for name, conf in refused:
        s = try_open(name, conf)
        if s is not None:
            print(json.dumps({"attempt": name, "opened": True, "zid": str(s.info.zid())}), flush=True)
            s.close()


if __name__ == "__main__":
    main()
