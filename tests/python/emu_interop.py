#!/usr/bin/env python3
"""Drives vehicle-emu with real pymavlink, as a BlueROV2 GCS (sysid 255) would.

Usage: emu_interop.py SCENARIO PORT
  SCENARIO: flight | params | interval | garbage | sonar | truth
  PORT:     the UDP port pymavlink listens on (udpin:127.0.0.1:PORT); the emulator sends there.

Prints one JSON object on stdout with what was observed (the Rust test asserts on it) and
exits 0, or exits 1 with {"error": ...} when the scenario could not run. Every timing is in
the vehicle's simulated time (time_boot_ms), and the GCS paces its heartbeats and pilot
input on that clock, so the result does not depend on the emulator's speed-up.
"""

import json
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

WALL_TIMEOUT_S = 60.0


class Gcs:
    def __init__(self, port):
        self.m = mavutil.mavlink_connection(
            "udpin:127.0.0.1:%d" % port, source_system=255, source_component=190
        )
        self.t_ms = 0  # latest vehicle time_boot_ms seen
        self.last_hb_sent_ms = None
        self.last_input_ms = None
        self.input = None  # (x, y, z, r) to stream at 10 Hz, or None
        self.texts = []  # (t_ms, severity, text)
        self.heartbeats = []  # (t_ms, base_mode, custom_mode, system_status)
        self.acks = []  # (t_ms, command, result)
        self.last = {}  # latest message of each type
        self.wall0 = time.time()

    def vehicle(self):
        return (self.m.target_system or 1), (self.m.target_component or 1)

    def pump(self, wall_s=0.02):
        """Receive for up to wall_s, keep heartbeats and pilot input going on sim time."""
        if time.time() - self.wall0 > WALL_TIMEOUT_S:
            raise TimeoutError("scenario took longer than %.0f s wall" % WALL_TIMEOUT_S)
        end = time.time() + wall_s
        got = []
        while True:
            msg = self.m.recv_match(blocking=True, timeout=max(0.0, end - time.time()))
            if msg is None:
                break
            got.append(msg)
            self.observe(msg)
            self.keep_alive()
            if time.time() >= end:
                break
        self.keep_alive()
        return got

    def observe(self, msg):
        t = msg.get_type()
        self.last[t] = msg
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None and tb > self.t_ms:
            self.t_ms = tb
        if t == "STATUSTEXT":
            self.texts.append((self.t_ms, msg.severity, msg.text))
        elif t == "HEARTBEAT" and msg.get_srcSystem() == 1:
            self.heartbeats.append((self.t_ms, msg.base_mode, msg.custom_mode, msg.system_status))
        elif t == "COMMAND_ACK":
            self.acks.append((self.t_ms, msg.command, msg.result))

    def keep_alive(self):
        if self.t_ms == 0:
            return
        if self.last_hb_sent_ms is None or self.t_ms - self.last_hb_sent_ms >= 1000:
            self.m.mav.heartbeat_send(
                mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
            self.last_hb_sent_ms = self.t_ms
        if self.input is not None and (
            self.last_input_ms is None or self.t_ms - self.last_input_ms >= 100
        ):
            x, y, z, r = self.input
            self.m.mav.manual_control_send(self.vehicle()[0], x, y, z, r, 0)
            self.last_input_ms = self.t_ms

    def wait(self, pred, sim_ms, what):
        """Pumps until pred(msg) holds for a received message; None after sim_ms of sim time."""
        start = self.t_ms
        while self.t_ms - start < sim_ms:
            for msg in self.pump():
                if pred(msg):
                    return msg
        return None

    def wait_sim(self, sim_ms):
        start = self.t_ms
        out = []
        while self.t_ms - start < sim_ms:
            out.extend(self.pump())
        return out

    def command(self, cmd, *params, sim_ms=1500):
        p = list(params) + [0.0] * (7 - len(params))
        sys_, comp = self.vehicle()
        self.m.mav.command_long_send(sys_, comp, cmd, 0, *p)
        ack = self.wait(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, sim_ms, "ack"
        )
        return None if ack is None else ack.result


def boot(port):
    g = Gcs(port)
    # Tell the test the socket is bound, so it can start the emulator (and its boot) now.
    print("READY", file=sys.stderr, flush=True)
    hb = g.m.wait_heartbeat(timeout=10)
    if hb is None:
        raise TimeoutError("no heartbeat from the emulator")
    g.observe(hb)
    g.keep_alive()
    first = {"type": hb.type, "autopilot": hb.autopilot, "base_mode": hb.base_mode,
             "custom_mode": hb.custom_mode, "sysid": hb.get_srcSystem(),
             "compid": hb.get_srcComponent(), "mavlink2": g.m.WIRE_PROTOCOL_VERSION == "2.0"}
    return g, first


def arm_with_retry(g):
    """Arms, retrying every 0.5 s of sim time while refused (ArduSub refuses at boot)."""
    refusals = []
    for _ in range(40):
        r = g.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if r == mavutil.mavlink.MAV_RESULT_ACCEPTED:
            return g.t_ms, refusals
        refusals.append((g.t_ms, r))
        g.wait_sim(500)
    return None, refusals


def scenario_flight(port):
    g, first = boot(port)
    g.input = (0, 0, 500, 0)  # neutral sticks on sim time
    armed_ms, refusals = arm_with_retry(g)
    mode_result = g.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 2)
    hb_mode = g.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1,
                     2000, "hb")
    lpn = g.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", 90_000, "lpn")
    first_lpn_ms = None if lpn is None else lpn.time_boot_ms

    # Descend 6 s with the throttle stick down (ALT_HOLD climb-rate control), settle 4 s at
    # neutral (depth hold), then 15 s forward at full stick with the throttle neutral.
    surface_depth = None if lpn is None else lpn.z
    g.input = (0, 0, 200, 0)
    g.wait_sim(6000)
    g.input = (0, 0, 500, 0)
    g.wait_sim(4000)
    depth0 = None
    samples = []
    g.input = (1000, 0, 500, 0)
    start = g.t_ms
    while g.t_ms - start < 15_000:
        for m in g.pump():
            if m.get_type() == "LOCAL_POSITION_NED":
                samples.append((m.time_boot_ms, m.x, m.y, m.z, m.vx))
    if samples:
        depth0 = samples[0][3]
    # Stop all pilot input (heartbeats continue) and watch the failsafe.
    g.input = None
    last_input_ms = g.last_input_ms
    texts_before = len(g.texts)
    g.wait_sim(6000)
    after = g.texts[texts_before:]
    lost = [t for (t, s, txt) in after if txt == "Lost manual control"]
    lost_sev = [s for (t, s, txt) in after if txt == "Lost manual control"]
    disarming = [t for (t, s, txt) in after if txt == "Disarming motors"]
    disarmed_hb = [t for (t, bm, cm, st) in g.heartbeats if t > last_input_ms and not bm & 128]

    last5 = [s for s in samples if s[0] >= samples[-1][0] - 5000] if samples else []
    speed = None
    if len(last5) >= 2:
        (t0, x0, y0, _, _), (t1, x1, y1, _, _) = last5[0], last5[-1]
        speed = ((x1 - x0) ** 2 + (y1 - y0) ** 2) ** 0.5 / ((t1 - t0) / 1000.0)
    return {
        "first_heartbeat": first,
        "refusals": refusals,
        "refusal_texts": [txt for (t, s, txt) in g.texts if txt.startswith("Arm:")],
        "armed_ms": armed_ms,
        "arm_text": any(txt == "Arming motors" for (_, _, txt) in g.texts),
        "mode_result": mode_result,
        "mode_after": None if hb_mode is None else hb_mode.custom_mode,
        "armed_base_mode": None if hb_mode is None else hb_mode.base_mode,
        "first_lpn_ms": first_lpn_ms,
        "n_samples": len(samples),
        "forward_speed_mps": speed,
        "forward_distance_m": (samples[-1][1] - samples[0][1]) if samples else None,
        "lateral_drift_m": (samples[-1][2] - samples[0][2]) if samples else None,
        "surface_depth_m": surface_depth,
        "depth_start_m": depth0,
        "depth_min_m": min(s[3] for s in samples) if samples else None,
        "depth_max_m": max(s[3] for s in samples) if samples else None,
        "last_input_ms": last_input_ms,
        "lost_after_ms": (lost[0] - last_input_ms) if lost else None,
        "lost_severity": lost_sev[0] if lost_sev else None,
        "disarming_after_ms": (disarming[0] - last_input_ms) if disarming else None,
        "disarmed_heartbeat_after_ms": (disarmed_hb[0] - last_input_ms) if disarmed_hb else None,
        "status_after": g.heartbeats[-1][3] if g.heartbeats else None,
    }


def scenario_params(port):
    g, _ = boot(port)
    g.wait_sim(200)
    sys_, comp = g.vehicle()

    def fetch(name):
        g.m.param_fetch_one(name)
        m = g.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 3000, name)
        return None if m is None else {"value": m.param_value, "type": m.param_type,
                                       "index": m.param_index, "count": m.param_count}

    out = {name: fetch(name) for name in
           ["JS_GAIN_DEFAULT", "FS_PILOT_TIMEOUT", "FS_GCS_ENABLE", "SYSID_MYGCS", "SR0_POSITION",
            "SIM_POS_DELAY"]}
    out["missing"] = fetch("NO_SUCH_PARAM")

    def set_(name, value):
        g.m.param_set_send(name, value)
        m = g.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 3000, name)
        return None if m is None else m.param_value

    out["set_timeout_1_5"] = set_("FS_PILOT_TIMEOUT", 1.5)
    out["set_timeout_10_clamped"] = set_("FS_PILOT_TIMEOUT", 10.0)
    out["set_speedup_read_only"] = set_("SIM_SPEEDUP", 123.0)
    out["readback_timeout"] = fetch("FS_PILOT_TIMEOUT")
    # Full list: every index exactly once.
    g.m.mav.param_request_list_send(sys_, comp)
    seen = {}
    count = None
    start = g.t_ms
    while g.t_ms - start < 3000:
        for m in g.pump():
            if m.get_type() == "PARAM_VALUE":
                seen[m.param_index] = m.param_id
                count = m.param_count
        if count is not None and len(seen) == count:
            break
    out["list_count"] = count
    out["list_received"] = len(seen)
    out["list_has_sr0"] = "SR0_EXTRA1" in seen.values()
    return out


def rate(g, msg_type, sim_ms):
    start = g.t_ms
    times = []
    while g.t_ms - start < sim_ms:
        for m in g.pump():
            if m.get_type() == msg_type:
                times.append(m.time_boot_ms)
    if len(times) < 2:
        return 0.0
    return (len(times) - 1) / ((times[-1] - times[0]) / 1000.0)


def scenario_interval(port):
    g, _ = boot(port)
    g.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", 60_000, "lpn")
    before = rate(g, "LOCAL_POSITION_NED", 5000)
    lpn_id = mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    r_fast = g.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn_id, 50_000)
    fast = rate(g, "LOCAL_POSITION_NED", 5000)
    r_off = g.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn_id, -1)
    g.wait_sim(300)
    off = rate(g, "LOCAL_POSITION_NED", 3000)
    r_default = g.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn_id, 0)
    default = rate(g, "LOCAL_POSITION_NED", 5000)
    # REQUEST_MESSAGE answered once.
    r_req = g.command(mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE,
                      mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    # The reply follows the ACK, possibly in the same receive batch.
    av = g.last.get("AUTOPILOT_VERSION") or g.wait(
        lambda m: m.get_type() == "AUTOPILOT_VERSION", 2000, "av")
    # REQUEST_DATA_STREAM POSITION at 10 Hz.
    sys_, comp = g.vehicle()
    g.m.mav.request_data_stream_send(sys_, comp, mavutil.mavlink.MAV_DATA_STREAM_POSITION, 10, 1)
    g.wait_sim(300)
    stream10 = rate(g, "LOCAL_POSITION_NED", 5000)
    return {"before_hz": before, "fast_result": r_fast, "fast_hz": fast, "off_result": r_off,
            "off_hz": off, "default_result": r_default, "default_hz": default,
            "request_message_result": r_req, "autopilot_version": av is not None,
            "stream10_hz": stream10}


def scenario_garbage(port):
    """Garbage datagrams between every MANUAL_CONTROL must neither stop nor delay input."""
    g, _ = boot(port)
    g.input = (0, 0, 500, 0)
    armed_ms, refusals = arm_with_retry(g)
    junk = [b"\xfd\xff\x00", b"\xfd", bytes(range(256)) * 2, b"\xfe\x09", b"hello"]
    sent_junk = 0
    acks_wall = []
    start = g.t_ms
    k = 0
    while g.t_ms - start < 10_000:
        g.m.write(junk[k % len(junk)])
        sent_junk += 1
        k += 1
        g.pump(0.01)
        if k % 20 == 0:
            # A command right behind garbage: its ACK must come back at once.
            w0 = time.time()
            g.m.write(b"\xfd\xff\x00")
            sent_junk += 1
            r = g.command(mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE,
                          mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, sim_ms=2000)
            acks_wall.append((time.time() - w0, r))
    lost = [t for (t, s, txt) in g.texts if txt == "Lost manual control" and t > armed_ms]
    still_armed = bool(g.heartbeats) and bool(g.heartbeats[-1][1] & 128)
    return {"armed_ms": armed_ms, "sent_junk": sent_junk, "lost_manual_control": len(lost),
            "still_armed": still_armed, "max_ack_wall_s": max(a for a, _ in acks_wall),
            "ack_results": sorted(set(r for _, r in acks_wall)), "n_acks": len(acks_wall),
            "heartbeats": len(g.heartbeats)}


def scenario_sonar(port):
    """Decodes the sonars' messages (started with a world whose quay wall stands ahead):
    OBSTACLE_DISTANCE's 72 bins, frame and increment, DISTANCE_SENSOR's orientation and
    limits, with the pose (LOCAL_POSITION_NED, ATTITUDE) of the moment beside each, for the
    Rust test to check against the geometry."""
    g, _ = boot(port)
    g.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", 60_000, "lpn")
    obstacle, distance = [], []
    start = g.t_ms
    # One revolution of the 20 m scan takes 19 s: 24 s sweeps every bin at least once.
    while g.t_ms - start < 24_000:
        for m in g.pump():
            t = m.get_type()
            lpn, att = g.last.get("LOCAL_POSITION_NED"), g.last.get("ATTITUDE")
            if lpn is None or att is None:
                continue
            pose = {"x": lpn.x, "y": lpn.y, "z": lpn.z, "yaw": att.yaw}
            if t == "OBSTACLE_DISTANCE":
                obstacle.append({"time_usec": m.time_usec, "distances": list(m.distances),
                                 "n": len(m.distances), "frame": m.frame,
                                 "increment": m.increment, "increment_f": m.increment_f,
                                 "angle_offset": m.angle_offset,
                                 "min_distance": m.min_distance, "max_distance": m.max_distance,
                                 "sensor_type": m.sensor_type, "pose": pose,
                                 "src": [m.get_srcSystem(), m.get_srcComponent()]})
            elif t == "DISTANCE_SENSOR":
                distance.append({"time_boot_ms": m.time_boot_ms,
                                 "current_distance": m.current_distance,
                                 "min_distance": m.min_distance, "max_distance": m.max_distance,
                                 "orientation": m.orientation, "type": m.type,
                                 "signal_quality": m.signal_quality, "pose": pose})
    return {"obstacle_distance": obstacle, "distance_sensor": distance,
            "sim_s": (g.t_ms - start) / 1000.0}
def scenario_truth(port):
    """The truth as ArduPilot SITL streams it: SIMSTATE in EXTRA1 beside ATTITUDE, SIM_STATE
    on REQUEST_MESSAGE and SET_MESSAGE_INTERVAL, sampled beside LOCAL_POSITION_NED (set to the
    same 10 Hz, so that every sample of each falls on the same vehicle instant). Messages that
    carry no time stamp (SIMSTATE, SIM_STATE) take the time of the ATTITUDE sent before them at
    that instant."""
    mav = mavutil.mavlink
    g, _ = boot(port)
    g.input = (0, 0, 500, 0)
    armed_ms, _ = arm_with_retry(g)
    mode_result = g.command(mav.MAV_CMD_DO_SET_MODE, 1, 2)  # ALT_HOLD
    origin_result = g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
    origin = g.last.get("GPS_GLOBAL_ORIGIN") or g.wait(
        lambda m: m.get_type() == "GPS_GLOBAL_ORIGIN", 2000, "origin")
    # One SIM_STATE on request, before any interval is set.
    g.last.pop("SIM_STATE", None)
    request_result = g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_SIM_STATE)
    requested = g.last.get("SIM_STATE") or g.wait(
        lambda m: m.get_type() == "SIM_STATE", 2000, "requested SIM_STATE")
    interval_result = g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SIM_STATE,
                                100_000)
    g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000)
    # Forward, right, turning and sinking a little: motion on every axis.
    g.input = (600, 300, 400, 250)
    g.wait_sim(3000)
    out = {"lpn": [], "attitude": [], "simstate": [], "sim_state": []}
    att_ms = None
    start = g.t_ms
    while g.t_ms - start < 10_000:
        for m in g.pump():
            t = m.get_type()
            if t == "ATTITUDE":
                att_ms = m.time_boot_ms
                out["attitude"].append([m.time_boot_ms, m.roll, m.pitch, m.yaw, m.rollspeed,
                                        m.pitchspeed, m.yawspeed])
            elif t == "LOCAL_POSITION_NED":
                out["lpn"].append([m.time_boot_ms, m.x, m.y, m.z, m.vx, m.vy, m.vz])
            elif t == "SIMSTATE" and att_ms is not None:
                out["simstate"].append([att_ms, m.roll, m.pitch, m.yaw, m.xacc, m.yacc, m.zacc,
                                        m.xgyro, m.ygyro, m.zgyro, m.lat, m.lng])
            elif t == "SIM_STATE" and att_ms is not None:
                out["sim_state"].append([att_ms, m.q1, m.q2, m.q3, m.q4, m.roll, m.pitch, m.yaw,
                                         m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro,
                                         m.lat, m.lon, m.alt, m.std_dev_horz, m.std_dev_vert,
                                         m.vn, m.ve, m.vd, m.lat_int, m.lon_int])
    out.update({
        "armed_ms": armed_ms,
        "mode_result": mode_result,
        "origin_result": origin_result,
        "origin": None if origin is None else [origin.latitude, origin.longitude,
                                               origin.altitude],
        "request_result": request_result,
        "requested": requested is not None,
        "interval_result": interval_result,
        "window_ms": g.t_ms - start,
    })
    return out


def main():
    if len(sys.argv) != 3:
        print(json.dumps({"error": "usage: emu_interop.py SCENARIO PORT"}))
        return 1
    scenario, port = sys.argv[1], int(sys.argv[2])
    fn = {"flight": scenario_flight, "params": scenario_params, "interval": scenario_interval,
          "garbage": scenario_garbage, "sonar": scenario_sonar,
          "truth": scenario_truth}.get(scenario)
    if fn is None:
        print(json.dumps({"error": "unknown scenario %r" % scenario}))
        return 1
    try:
        out = fn(port)
    except Exception as e:  # report, do not hang the Rust test
        print(json.dumps({"error": "%s: %s" % (type(e).__name__, e)}))
        return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
