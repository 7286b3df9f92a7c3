#!/usr/bin/env python3
"""Tries to get into a secure mag run the ways a hostile host on its network would, and prints one
JSON line per attempt for tests/runtime.rs to check:

- sessions the router must refuse: plain TCP, QUIC without a client certificate, a certificate of
  another authority, the actor's certificate with a wrong password ({"attempt": ..., "opened": bool});
- with the actor's own certificate and password: a Control::Stop on mag/<run>/control and a policy
  update on mag/<run>/policy (payloads encoded by the test), which the access rules must drop
  ({"attempt": "actor_puts", "opened": true, "zid": ...});
- with the monitor's: the run's metrics are read, and a stop put on the control key is dropped
  ({"attempt": "monitor", "metrics": N, "zid": ...}).

    intrude.py --certs DIR --foreign DIR --router HOST:PORT --run NAME --stop FILE --policy FILE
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
    a = p.parse_args()
    quic = f"quic/{a.router}"
    actor = f"{a.certs}/actor.json5"
    link = "transport__link__tls__"
    stop = open(a.stop, "rb").read()
    policy = open(a.policy, "rb").read()
    # While the run is young: the monitor, then the actor's puts; the refusals last.
    s = try_open("monitor", config(f"{a.certs}/monitor.json5", quic))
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
        print(json.dumps({"attempt": "actor_puts", "opened": True, "zid": str(s.info.zid())}), flush=True)
        time.sleep(1)
        s.close()

    refused = [
        ("plain_tcp", config(None, f"tcp/{a.router}")),
        # The authority is trusted, but no certificate is presented.
        ("no_certificate", config(None, quic, **{
            "transport__link__protocols": ["quic"],
            link + "root_ca_certificate": f"{a.certs}/ca.pem",
        })),
        ("foreign_authority", config(f"{a.foreign}/actor.json5", quic, **{
            link + "root_ca_certificate": f"{a.certs}/ca.pem",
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
