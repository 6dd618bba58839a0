#!/usr/bin/env python3
"""A MAVLink router with a second GCS on it, as BlueOS's router and Cockpit beside the companion.

Usage: second_gcs.py SCENARIO VEHICLE_PORT COMPANION_PORT
  SCENARIO:       takeover | pause | abort
  VEHICLE_PORT:   we listen here (udpin); the emulator sends to it (--out udpout:127.0.0.1:PORT)
  COMPANION_PORT: the companion listens here (udpin); we send to it

Every datagram is forwarded between the vehicle and the companion, as mavlink-router does,
and the second GCS (system 255, component 240 = MAV_COMP_ID_UDP_BRIDGE, what Cockpit sends
as through mavlink2rest) sends its own frames to both, through the same sockets: pilot input
(MANUAL_CONTROL), and COMMAND_LONGs to the companion (255/191). Its actions are paced on the
vehicle's clock (LOCAL_POSITION_NED time_boot_ms), so the scenario does not depend on how
fast the emulator runs. Prints "ready" on stderr once bound; when stdin closes (the test saw
the companion end), prints one JSON object of what it observed on stdout and exits.
"""

import json
import os
import select
import socket
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

COMPANION = (255, 191)
PILOT = (255, 240)
WALL_TIMEOUT_S = 240.0


class Router:
    def __init__(self, scenario, vport, cport):
        self.scenario = scenario
        self.sv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sv.bind(("127.0.0.1", vport))
        self.sc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sc.bind(("127.0.0.1", 0))
        self.companion = ("127.0.0.1", cport)
        self.vehicle = None
        self.from_vehicle = mav.MAVLink(None)
        self.from_vehicle.robust_parsing = True
        self.from_companion = mav.MAVLink(None)
        self.from_companion.robust_parsing = True
        self.pilot = mav.MAVLink(None, srcSystem=PILOT[0], srcComponent=PILOT[1])
        self.t_ms = 0
        self.pos = None
        self.vel = None
        self.flying_setpoints = 0
        self.next_hb_wall = 0.0
        self.state = "wait-flying"
        self.t_state_ms = 0
        self.next_pilot_ms = 0
        self.r = {
            "scenario": scenario,
            "acks": [],
            "companion_texts": [],
            "companion_setpoints_during_takeover": 0,
            "companion_overrides_taking_channels": 0,
            "companion_nonneutral_during_pause": 0,
            "pilot_frames": 0,
        }

    def send_pilot(self, msg):
        b = msg.pack(self.pilot)
        if self.vehicle:
            self.sv.sendto(b, self.vehicle)
        self.sc.sendto(b, self.companion)

    def command(self, command, p1):
        self.send_pilot(
            self.pilot.command_long_encode(
                COMPANION[0], COMPANION[1], command, 0, p1, 0, 0, 0, 0, 0, 0
            )
        )

    def on_vehicle(self, m):
        t = m.get_type()
        if t == "LOCAL_POSITION_NED":
            self.t_ms = m.time_boot_ms
            self.pos = (m.x, m.y)
            self.vel = (m.vx, m.vy)
            self.tick()

    def on_companion(self, m):
        src = (m.get_srcSystem(), m.get_srcComponent())
        if src != COMPANION:
            return
        t = m.get_type()
        if t == "MANUAL_CONTROL":
            if m.x != 0 or m.y != 0:
                self.flying_setpoints += 1
            if self.state == "takeover":
                self.r["companion_setpoints_during_takeover"] += 1
            if self.state == "paused" and (m.x != 0 or m.y != 0 or m.r != 0 or m.z != 500):
                self.r["companion_nonneutral_during_pause"] += 1
        elif t == "RC_CHANNELS_OVERRIDE":
            chans = [m.chan1_raw, m.chan2_raw, m.chan3_raw, m.chan4_raw, m.chan5_raw, m.chan6_raw]
            if any(c not in (0, 65535) for c in chans) and self.state == "takeover":
                self.r["companion_overrides_taking_channels"] += 1
        elif t == "COMMAND_ACK":
            if (m.target_system, m.target_component) == PILOT:
                self.r["acks"].append(
                    {"state": self.state, "command": m.command, "result": m.result, "t_s": self.t_ms / 1e3}
                )
        elif t == "STATUSTEXT":
            self.r["companion_texts"].append(m.text)

    def go(self, state):
        self.state = state
        self.t_state_ms = self.t_ms

    def since_s(self):
        return (self.t_ms - self.t_state_ms) / 1e3

    def tick(self):
        """The scenario, on the vehicle's clock (called at each LOCAL_POSITION_NED)."""
        s = self.state
        if s == "wait-flying":
            if self.flying_setpoints >= 60:
                if self.scenario == "takeover":
                    self.r["takeover_at_s"] = self.t_ms / 1e3
                    self.r["pos_at_takeover"] = self.pos
                    self.go("takeover")
                    self.next_pilot_ms = self.t_ms
                    # The pilot's first input now, in this tick.
                    self.tick()
                elif self.scenario == "pause":
                    self.command(mav.MAV_CMD_DO_PAUSE_CONTINUE, 0)
                    self.go("paused")
                elif self.scenario == "abort":
                    self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)
                    self.go("aborted")
        elif s == "takeover":
            # The pilot pushes forward and right at 10 Hz for 3 s of vehicle time.
            if self.t_ms >= self.next_pilot_ms:
                self.send_pilot(self.pilot.manual_control_encode(1, 500, 300, 500, 0, 0))
                self.r["pilot_frames"] += 1
                self.next_pilot_ms = self.t_ms + 100
                if self.since_s() >= 1.5 and "early_resume" not in self.r:
                    # Too soon after the pilot's last input: must be refused.
                    self.r["early_resume"] = True
                    self.command(mav.MAV_CMD_DO_PAUSE_CONTINUE, 1)
            if self.since_s() >= 3.0:
                self.r["pos_after_pilot"] = self.pos
                self.go("quiet")
        elif s == "quiet":
            if self.since_s() >= 7.0:
                self.command(mav.MAV_CMD_MISSION_START, 0)
                self.go("resumed")
        elif s == "paused":
            if 8.0 <= self.since_s():
                self.r["pause_speed_mps"] = max(
                    self.r.get("pause_speed_mps", 0.0), (self.vel[0] ** 2 + self.vel[1] ** 2) ** 0.5
                )
            if self.since_s() >= 10.0:
                self.command(mav.MAV_CMD_DO_PAUSE_CONTINUE, 1)
                self.go("resumed")

    def run(self):
        sys.stderr.write("ready\n")
        sys.stderr.flush()
        wall0 = time.time()
        while time.time() - wall0 < WALL_TIMEOUT_S:
            now = time.time()
            if now >= self.next_hb_wall:
                # The second GCS's own heartbeat, as Cockpit sends it.
                self.next_hb_wall = now + 1.0
                self.send_pilot(
                    self.pilot.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4)
                )
            ready, _, _ = select.select([self.sv, self.sc, sys.stdin], [], [], 0.2)
            for s in ready:
                if s is sys.stdin:
                    if not sys.stdin.readline():
                        return
                    continue
                data, addr = s.recvfrom(65535)
                if s is self.sv:
                    self.vehicle = addr
                    self.sc.sendto(data, self.companion)
                    for m in self.from_vehicle.parse_buffer(data) or []:
                        self.on_vehicle(m)
                else:
                    if self.vehicle:
                        self.sv.sendto(data, self.vehicle)
                    for m in self.from_companion.parse_buffer(data) or []:
                        self.on_companion(m)
        self.r["error"] = "wall timeout"


def main():
    scenario, vport, cport = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    r = Router(scenario, vport, cport)
    r.run()
    r.r["final_state"] = r.state
    print(json.dumps(r.r))


if __name__ == "__main__":
    main()
