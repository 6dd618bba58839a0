"""Control-path latency from a companion .tlog: for each setpoint sent (MANUAL_CONTROL or
RC_CHANNELS_OVERRIDE), the time since the latest LOCAL_POSITION_NED received before it;
each sample answered once (the first setpoint after it). Both are logged by the link at
the moment of receipt / send (wall clock, µs)."""
import sys
from pymavlink import mavutil

def main(path):
    m = mavutil.mavlink_connection(path, dialect="ardupilotmega")
    last_rx = None
    answered = True
    lat = []
    msgs = []
    while True:
        msg = m.recv_match(blocking=False)
        if msg is None:
            break
        msgs.append(msg)
    # The survey: from the first setpoint with a horizontal demand to the last one (the
    # dive and the wind-down stream keep-alives that answer no sample).
    def horiz(x):
        if x.get_type() == "MANUAL_CONTROL":
            return x.x != 0 or x.y != 0
        if x.get_type() == "RC_CHANNELS_OVERRIDE":
            return x.chan5_raw not in (0, 1500, 65535) or x.chan6_raw not in (0, 1500, 65535)
        return False
    sp = [i for i, x in enumerate(msgs) if x.get_srcSystem() == 255 and horiz(x)]
    msgs = msgs[sp[0]:sp[-1] + 1]
    it = iter(msgs)
    while True:
        msg = next(it, None)
        if msg is None:
            break
        t = msg._timestamp
        k = msg.get_type()
        src = msg.get_srcSystem()
        if k == "LOCAL_POSITION_NED" and src != 255:
            last_rx = t
            answered = False
        elif k in ("MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE") and src == 255:
            if last_rx is not None and not answered:
                lat.append((t - last_rx) * 1e3)
                answered = True
    lat.sort()
    n = len(lat)
    q = lambda p: lat[min(n - 1, int(p * n))]
    print(f"{path}: samples {n} p50 {q(0.5):.3f} ms p99 {q(0.99):.3f} ms max {lat[-1]:.3f} ms")

for p in sys.argv[1:]:
    main(p)
