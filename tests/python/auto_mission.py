#!/usr/bin/env python3
"""Flies a mission in AUTO on vehicle-emu with real pymavlink, as a QGroundControl user's ground
station does with ArduSub: upload (MISSION_COUNT, MISSION_ITEM_INT per request, retried while the
vehicle answers NO_SPACE at boot), download it back, PARAM_SET of WPNAV_SPEED / WPNAV_RADIUS,
MAV_CMD_DO_SET_MODE AUTO (3), arm, then neutral MANUAL_CONTROL and heartbeats on the vehicle's
clock until MISSION_ITEM_REACHED of the last item.

Usage: auto_mission.py square PORT
       auto_mission.py plan PORT FILE.plan [WPNAV_SPEED_CMS WPNAV_RADIUS_CM]

`square` uploads a 6 m square at 2 m depth round the emulator's origin (read from
GPS_GLOBAL_ORIGIN); `plan` the SimpleItems of a QGroundControl .plan file (`planner plan --qgc`).
Prints one JSON object: the mission time (arming to the last MISSION_ITEM_REACHED, simulated s),
the items reached in order, the MISSION_CURRENT seqs seen, what the download gave back, and the
cross-track error of the true position (SIMSTATE) from the uploaded polyline, p50 / p95 / max.
"""

import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import emu_interop  # noqa: E402
from emu_interop import arm_with_retry, boot  # noqa: E402
from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink

_observe = emu_interop.Gcs.observe


def observe(self, msg):
    """Gcs.observe, also keeping every MISSION_ITEM_REACHED (some arrive while a helper waits)."""
    _observe(self, msg)
    if msg.get_type() == "MISSION_ITEM_REACHED":
        self.__dict__.setdefault("reached_log", []).append((self.t_ms, msg.seq))


emu_interop.Gcs.observe = observe
EARTH_R_M = 6378100.0  # ArduPilot's RADIUS_OF_EARTH


def local(origin, lat, lon):
    """ArduPilot's flat-earth offset (north, east) of lat/lon from origin (degrees)."""
    n = math.radians(lat - origin[0]) * EARTH_R_M
    e = math.radians(lon - origin[1]) * EARTH_R_M * math.cos(math.radians((lat + origin[0]) / 2))
    return n, e


def to_segment(p, a, b):
    dx, dy = b[0] - a[0], b[1] - a[1]
    l2 = dx * dx + dy * dy
    t = 0.0 if l2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)


def upload(g, items):
    """items: (frame, command, p1..p4, lat_e7, lon_e7, alt) including home as item 0.
    Returns (result, no_space_answers, texts)."""
    sys_, comp = g.vehicle()
    no_space = 0
    for _attempt in range(20):
        g.m.mav.mission_count_send(sys_, comp, len(items), M.MAV_MISSION_TYPE_MISSION)
        start = g.t_ms
        while g.t_ms - start < 10_000:
            done = None
            for m in g.pump():
                t = m.get_type()
                if t in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
                    f, c, p1, p2, p3, p4, x, y, z = items[m.seq]
                    g.m.mav.mission_item_int_send(sys_, comp, m.seq, f, c, 0, 1, p1, p2, p3, p4,
                                                  x, y, z, M.MAV_MISSION_TYPE_MISSION)
                elif t == "MISSION_ACK":
                    done = m.type
            if done is not None:
                break
        if done == M.MAV_MISSION_NO_SPACE:
            # ArduSub's storage is not up yet at boot: wait and try again.
            no_space += 1
            g.wait_sim(1000)
            continue
        return done, no_space
    return None, no_space


def download(g):
    sys_, comp = g.vehicle()
    g.m.mav.mission_request_list_send(sys_, comp, M.MAV_MISSION_TYPE_MISSION)
    cnt = g.wait(lambda m: m.get_type() == "MISSION_COUNT", 3000, "count")
    if cnt is None:
        return None
    out = []
    for seq in range(cnt.count):
        g.m.mav.mission_request_int_send(sys_, comp, seq, M.MAV_MISSION_TYPE_MISSION)
        it = g.wait(lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq, 3000, "item")
        if it is None:
            return None
        out.append(it)
    g.m.mav.mission_ack_send(sys_, comp, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
    return out


def set_param(g, name, value):
    sys_, comp = g.vehicle()
    g.m.mav.param_set_send(sys_, comp, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32)
    m = g.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 3000, "param")
    return None if m is None else m.param_value


def fly(port, mission_fn, wpnav_speed, wpnav_radius, sim_limit_ms):
    g, _first = boot(port)
    g.input = (0, 0, 500, 0)  # neutral sticks, as QGC with a joystick sends them
    origin_msg = g.wait(lambda m: m.get_type() == "GPS_GLOBAL_ORIGIN", 120_000, "origin")
    if origin_msg is None:
        raise TimeoutError("no GPS_GLOBAL_ORIGIN (no position estimate)")
    origin = (origin_msg.latitude * 1e-7, origin_msg.longitude * 1e-7)
    items = mission_fn(origin)
    result, no_space = upload(g, items)
    back = download(g) or []
    speed = set_param(g, "WPNAV_SPEED", wpnav_speed)
    radius = set_param(g, "WPNAV_RADIUS", wpnav_radius)
    mode = g.command(M.MAV_CMD_DO_SET_MODE, 1, 3)
    armed_ms, _refusals = arm_with_retry(g)
    track = [local(origin, x * 1e-7, y * 1e-7) for (_, c, _, _, _, _, x, y, _) in items[1:]
             if c == M.MAV_CMD_NAV_WAYPOINT]
    last_seq = len(items) - 1
    reached, reached_s, currents, errs = [], [], [], []
    end_ms = None
    while armed_ms is not None and g.t_ms - armed_ms < sim_limit_ms:
        for m in g.pump():
            t = m.get_type()
            if t == "MISSION_CURRENT":
                if not currents or currents[-1] != m.seq:
                    currents.append(m.seq)
            elif t == "SIMSTATE":
                p = local(origin, m.lat * 1e-7, m.lng * 1e-7)
                errs.append(min(to_segment(p, a, b) for a, b in zip(track, track[1:])))
        log = g.__dict__.get("reached_log", [])
        if any(seq == last_seq for (_, seq) in log):
            end_ms = max(t for (t, seq) in log if seq == last_seq)
            break
    g.wait_sim(1000)
    for (t, seq) in g.__dict__.get("reached_log", []):
        reached.append(seq)
        reached_s.append(None if armed_ms is None else round((t - armed_ms) / 1000.0, 1))
    state = g.last.get("MISSION_CURRENT")
    errs.sort()
    q = (lambda f: errs[min(len(errs) - 1, int(f * len(errs)))]) if errs else (lambda f: None)
    return {
        "upload": result,
        "no_space_answers": no_space,
        "only_n_text": any(txt.startswith("Only ") for (_, _, txt) in g.texts),
        "download": [{"seq": it.seq, "command": it.command, "frame": it.frame,
                      "param1": it.param1, "param2": it.param2, "x": it.x, "y": it.y,
                      "z": it.z} for it in back],
        "wpnav_speed": speed,
        "wpnav_radius": radius,
        "mode_result": mode,
        "armed_ms": armed_ms,
        "n_items": len(items) - 1,
        "reached": reached,
        "reached_s": reached_s,
        "currents": currents,
        "final_state": None if state is None else state.mission_state,
        "mission_time_s": None if end_ms is None else (end_ms - armed_ms) / 1000.0,
        "xtrack_p50_m": q(0.50),
        "xtrack_p95_m": q(0.95),
        "xtrack_max_m": errs[-1] if errs else None,
        "reached_texts": sum(1 for (_, _, txt) in g.texts if txt.startswith("Reached command #")),
    }


def square(origin):
    def wp(n, e, depth):
        lat = origin[0] + math.degrees(n / EARTH_R_M)
        lon = origin[1] + math.degrees(e / (EARTH_R_M * math.cos(math.radians((lat + origin[0]) / 2))))
        # QGC: relative-altitude INT frame, hold 0, acceptance radius, pass 0, yaw NaN.
        return (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0.0, 0.5, 0.0,
                float("nan"), round(lat * 1e7), round(lon * 1e7), -depth)
    home = wp(0, 0, 0)
    home = (M.MAV_FRAME_GLOBAL_INT,) + home[1:8] + (0.0,)
    return [home] + [wp(n, e, 2.0) for (n, e) in [(0, 0), (6, 0), (6, 6), (0, 6), (0, 0)]]


def from_plan(path):
    with open(path) as f:
        plan = json.load(f)
    m = plan["mission"]
    hlat, hlon, _ = m["plannedHomePosition"]

    def items(_origin):
        out = [(M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 0.0, 0.0,
                round(hlat * 1e7), round(hlon * 1e7), 0.0)]
        for it in m["items"]:
            if it.get("type") != "SimpleItem":
                continue
            p = [float("nan") if v is None else float(v) for v in it["params"]]
            frame = it["frame"]
            # QGC sends the _INT frames over MISSION_ITEM_INT.
            frame = {0: M.MAV_FRAME_GLOBAL_INT, 3: M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                     10: M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}.get(frame, frame)
            out.append((frame, it["command"], p[0], p[1], p[2], p[3], round(p[4] * 1e7),
                        round(p[5] * 1e7), p[6]))
        return out
    return items


def main():
    if len(sys.argv) < 3:
        print(json.dumps({"error": "usage: auto_mission.py square|plan PORT [FILE.plan [SPEED RADIUS]]"}))
        return 1
    scenario, port = sys.argv[1], int(sys.argv[2])
    try:
        if scenario == "square":
            out = fly(port, square, 50, 30, 200_000)
        elif scenario == "plan":
            speed = float(sys.argv[4]) if len(sys.argv) > 4 else 30
            radius = float(sys.argv[5]) if len(sys.argv) > 5 else 30
            emu_interop.WALL_TIMEOUT_S = 3600.0
            out = fly(port, from_plan(sys.argv[3]), speed, radius, 20_000_000)
        else:
            print(json.dumps({"error": "unknown scenario %r" % scenario}))
            return 1
    except Exception as e:  # report, do not hang the Rust test
        print(json.dumps({"error": "%s: %s" % (type(e).__name__, e)}))
        return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
