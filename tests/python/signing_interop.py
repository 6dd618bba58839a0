#!/usr/bin/env python3
"""MAVLink 2 signing between real pymavlink and vehicle-emu.

Usage: signing_interop.py SCENARIO PORT [PASSPHRASE]
  SCENARIO: same_key | no_key | wrong_key | replay | setup
  PORT:     the UDP port pymavlink listens on (udpin:127.0.0.1:PORT).
  PASSPHRASE: the key, hashed as MAVProxy's `signing setup` does (SHA-256).

The GCS is emu_interop.Gcs (sysid 255, paced on the vehicle's time_boot_ms). Prints one
JSON object of what was observed; the Rust test (tests/tests/signing_pymavlink.rs) asserts
on it and on the emulator's own counters.
"""

import hashlib
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from emu_interop import Gcs  # noqa: E402

ARM = mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM


def key_of(passphrase):
    # MAVProxy/modules/mavproxy_signing.py passphrase_to_key
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def start(port, key=None, accept_all=False):
    g = Gcs(port)
    if key is not None:
        cb = (lambda mav, msgid: True) if accept_all else None
        g.m.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=cb)
    print("READY", file=sys.stderr, flush=True)
    hb = g.m.wait_heartbeat(timeout=10)
    if hb is None:
        raise TimeoutError("no heartbeat from the emulator")
    g.observe(hb)
    g.keep_alive()
    g.input = (0, 0, 500, 0)
    return g


def try_arm(g, attempts=12):
    """Arms, retrying every 0.5 s of sim time; returns (armed_ms, results)."""
    results = []
    for _ in range(attempts):
        r = g.command(ARM, 1)
        results.append(r)
        if r == mavutil.mavlink.MAV_RESULT_ACCEPTED:
            return g.t_ms, results
        g.wait_sim(500)
    return None, results


def armed_now(g):
    hb = g.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1, 2000, "hb")
    return None if hb is None else bool(hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def signing_stats(g):
    s = g.m.mav.signing
    return {"goodsig": s.goodsig_count, "badsig": s.badsig_count, "sig_count": s.sig_count,
            "unsigned": s.unsigned_count, "reject": s.reject_count}


def texts(g):
    return [txt for (_, _, txt) in g.texts]


def scenario_same_key(port, passphrase):
    g = start(port, key_of(passphrase))
    armed_ms, results = try_arm(g)
    return {"armed_ms": armed_ms, "results": results, "armed": armed_now(g),
            "signing": signing_stats(g), "texts": texts(g)}


def scenario_no_key(port, _passphrase):
    g = start(port)
    armed_ms, results = try_arm(g, attempts=6)
    g.wait_sim(1000)
    return {"armed_ms": armed_ms, "results": results, "armed": armed_now(g),
            "signing": signing_stats(g), "texts": texts(g)}


def scenario_wrong_key(port, passphrase):
    # Signs with another key; accepts the vehicle's frames whatever their signature so
    # that it can watch what the vehicle says.
    g = start(port, key_of(passphrase + " (wrong)"), accept_all=True)
    armed_ms, results = try_arm(g, attempts=6)
    g.wait_sim(1000)
    return {"armed_ms": armed_ms, "results": results, "armed": armed_now(g),
            "signing": signing_stats(g), "texts": texts(g)}


def scenario_replay(port, passphrase):
    g = start(port, key_of(passphrase))
    armed_ms = None
    raw = None
    for _ in range(12):
        sys_, comp = g.vehicle()
        msg = g.m.mav.command_long_encode(sys_, comp, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
        raw = bytes(msg.pack(g.m.mav))  # signed now, with this timestamp
        g.m.write(raw)
        ack = g.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == ARM, 1500, "ack")
        if ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED:
            armed_ms = g.t_ms
            break
        g.wait_sim(500)
    disarm = g.command(ARM, 0)
    armed_after_disarm = armed_now(g)
    # The captured arm, byte for byte, three times.
    acks_before = len(g.acks)
    for _ in range(3):
        g.m.write(raw)
        g.wait_sim(300)
    g.wait_sim(1000)
    replay_acks = [a for a in g.acks[acks_before:] if a[1] == ARM]
    return {"armed_ms": armed_ms, "disarm_result": disarm, "armed_after_disarm": armed_after_disarm,
            "replay_acks": len(replay_acks), "armed_after_replay": armed_now(g),
            "signing": signing_stats(g), "texts": texts(g)}


def scenario_setup(port, passphrase):
    # As MAVProxy's `signing setup PASSPHRASE`: SETUP_SIGNING to the vehicle, then the
    # same key on our side.
    g = start(port)
    key = key_of(passphrase)
    import time
    initial = int((max(time.time(), 1420070400) - 1420070400) * 1e5)
    sys_, comp = g.vehicle()
    g.m.mav.setup_signing_send(sys_, comp, list(key), initial)
    g.m.setup_signing(key, sign_outgoing=True)
    g.wait_sim(500)
    good0 = g.m.mav.signing.goodsig_count
    armed_ms, results = try_arm(g)
    return {"armed_ms": armed_ms, "results": results, "armed": armed_now(g),
            "goodsig_after_setup": g.m.mav.signing.goodsig_count - good0,
            "signing": signing_stats(g), "texts": texts(g)}


SCENARIOS = {
    "same_key": scenario_same_key,
    "no_key": scenario_no_key,
    "wrong_key": scenario_wrong_key,
    "replay": scenario_replay,
    "setup": scenario_setup,
}


def main():
    name, port = sys.argv[1], int(sys.argv[2])
    passphrase = sys.argv[3] if len(sys.argv) > 3 else "subsweep"
    try:
        out = SCENARIOS[name](port, passphrase)
    except Exception as e:  # reported to the Rust test as JSON
        print(json.dumps({"error": "%s: %s" % (type(e).__name__, e)}))
        sys.exit(1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
